"""Cost of one training episode against the bare simulation of the same month (issue 3 target: ratio <= 2).

Building A, January, all 15 zones in one simulation, in the same process:

- ``bare``: the patched model with no callbacks and no variable requests (one fresh EnergyPlus run);
- ``episode``: PPO training episodes with the library's settings (actions sampled every step, batched updates of
  all zones every ``n_steps``), ``episodes_per_simulation`` of them in one EnergyPlus run as ``bsel library
  train`` runs them (input, sizing and initialisation once, a warm-up per episode); the cost per episode;
- ``episode_fresh``: one training episode in a fresh EnergyPlus run of its own (``episodes_per_simulation = 1``);
- ``same_actions``: the episodes' own actions replayed by a controller that costs nothing, in one EnergyPlus run
  as well. It separates what the simulation itself costs under control (EnergyPlus sub-steps the HVAC more
  often when the minimum flow changes every step: ``hvac_timesteps_training`` against
  ``hvac_timesteps_default`` under the default controller) from what PPO costs (``agent_s``: time inside
  act/observe/finish per episode, updates included).

Prints the figures, then one JSON line ``{"ratio": R, ...}``.
"""

from __future__ import annotations

import json
import statistics
import time

import torch

from bsel.buildings import get_building
from bsel.policies.ppo import BatchedPPO
from bsel.policies.train import RunSpec, TrainConfig, TrainingController, _ppo_config
from bsel.sim import PatchOptions, build_runner


class _TimedController:
    """Wraps a training controller and adds up the seconds spent inside it (acting and finishing episodes)."""

    def __init__(self, controller, zones):
        self.controller, self.zones, self.seconds = controller, zones, 0.0

    def __call__(self, states, info):
        t0 = time.perf_counter()
        try:
            return self.controller(states, info)
        finally:
            self.seconds += time.perf_counter() - t0

    def finish(self, _episode, result) -> None:
        t0 = time.perf_counter()
        self.controller.finish(result.records, self.zones)
        self.seconds += time.perf_counter() - t0


def main(repeats: int = 2, episodes_per_simulation: int | None = None) -> dict:
    from benchmarks.control_loop import bare_run

    torch.set_num_threads(1)
    config = TrainConfig()
    per_sim = episodes_per_simulation or config.episodes_per_simulation
    runner = build_runner(get_building(config.building), PatchOptions(start=config.start, days=config.days))
    zones = runner.zones
    agent = BatchedPPO(len(zones), _ppo_config(config, RunSpec("base", 0.0, 0)), zone_names=zones)
    timed = _TimedController(TrainingController(agent), zones)
    default_steps = runner.run(None).hvac_timesteps
    bare, episode, fresh, same, agent_s, hvac_steps = [], [], [], [], [], []
    for i in range(repeats):
        bare.append(bare_run(runner))
        t0 = time.perf_counter()
        result = runner.run(timed)
        timed.finish(0, result)
        fresh.append(time.perf_counter() - t0)
        timed.seconds = 0.0
        t0 = time.perf_counter()
        results = runner.run_many([timed] * per_sim, on_result=timed.finish)
        episode.append((time.perf_counter() - t0) / per_sim)
        agent_s.append(timed.seconds / per_sim)
        hvac_steps.extend(r.hvac_timesteps for r in results)
        replays = [
            (lambda states, info, a=r.records["commanded_action"].to_numpy().reshape(-1, len(zones)): a[info.step])
            for r in results
        ]
        t0 = time.perf_counter()
        runner.run_many(replays)
        same.append((time.perf_counter() - t0) / per_sim)
        print(
            f"repeat {i + 1}: bare {bare[-1]:.2f} s; training episode {episode[-1]:.2f} s "
            f"({per_sim} per EnergyPlus run; agent {agent_s[-1]:.2f} s), in a fresh run {fresh[-1]:.2f} s; "
            f"same actions replayed {same[-1]:.2f} s ({agent.n_updates} updates so far)",
            flush=True,
        )
    b, e, f, s, a = (statistics.median(v) for v in (bare, episode, fresh, same, agent_s))
    out = {
        "ratio": round(e / b, 3),
        "bare_s": round(b, 3),
        "episode_s": round(e, 3),
        "episodes_per_simulation": per_sim,
        "episode_fresh_s": round(f, 3),
        "ratio_fresh": round(f / b, 3),
        "agent_s": round(a, 3),
        "same_actions_s": round(s, 3),
        "same_actions_ratio": round(s / b, 3),
        "ratio_vs_same_actions": round(e / s, 3),
        "hvac_timesteps_default": default_steps,
        "hvac_timesteps_training": int(statistics.median(hvac_steps)),
        "repeats": repeats,
        "zones": len(zones),
        "steps": runner.patched.n_steps,
        "n_steps": config.n_steps,
        "n_epochs": config.n_epochs,
    }
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
