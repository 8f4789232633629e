"""Cost of one training episode against the bare simulation of the same month (issue 3 target: ratio <= 2).

Building A, January, all 15 zones in one simulation, in the same process:

- ``bare``: the patched model with no callbacks and no variable requests;
- ``episode``: one PPO training episode with the library's settings (actions sampled every step, batched updates
  of all zones every ``n_steps``);
- ``same_actions``: the episode's own actions replayed by a controller that costs nothing. It separates what the
  simulation itself costs under control (EnergyPlus sub-steps the HVAC more often when the minimum flow changes
  every step: ``hvac_timesteps_training`` against ``hvac_timesteps_default`` under the default controller) from
  what PPO costs (``agent_s``: time inside act/observe, updates included).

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
    """Wraps a controller and adds up the seconds spent inside it."""

    def __init__(self, controller):
        self.controller, self.seconds = controller, 0.0

    def __call__(self, states, info):
        t0 = time.perf_counter()
        try:
            return self.controller(states, info)
        finally:
            self.seconds += time.perf_counter() - t0


def main(repeats: int = 2) -> dict:
    from bsel.bench.control_loop import bare_run

    torch.set_num_threads(1)
    config = TrainConfig()
    runner = build_runner(get_building(config.building), PatchOptions(start=config.start, days=config.days))
    agent = BatchedPPO(len(runner.zones), _ppo_config(config, RunSpec("base", 0.0, 0)), zone_names=runner.zones)
    controller = TrainingController(agent)
    default_steps = runner.run(None).hvac_timesteps
    bare, episode, same, agent_s, hvac_steps = [], [], [], [], []
    for i in range(repeats):
        bare.append(bare_run(runner))
        timed = _TimedController(controller)
        t0 = time.perf_counter()
        result = runner.run(timed)
        controller.finish(result.records, runner.zones)
        episode.append(time.perf_counter() - t0)
        agent_s.append(timed.seconds)
        hvac_steps.append(result.hvac_timesteps)
        actions = result.records["commanded_action"].to_numpy().reshape(-1, len(runner.zones))
        t0 = time.perf_counter()
        runner.run(lambda states, info, actions=actions: actions[info.step])
        same.append(time.perf_counter() - t0)
        print(
            f"repeat {i + 1}: bare {bare[-1]:.2f} s, training episode {episode[-1]:.2f} s "
            f"(agent {agent_s[-1]:.2f} s), same actions replayed {same[-1]:.2f} s ({agent.n_updates} updates so far)",
            flush=True,
        )
    b, e, s, a = (statistics.median(v) for v in (bare, episode, same, agent_s))
    out = {
        "ratio": round(e / b, 3),
        "bare_s": round(b, 3),
        "episode_s": round(e, 3),
        "agent_s": round(a, 3),
        "same_actions_s": round(s, 3),
        "same_actions_ratio": round(s / b, 3),
        "ratio_vs_same_actions": round(e / s, 3),
        "hvac_timesteps_default": default_steps,
        "hvac_timesteps_training": int(statistics.median(hvac_steps)),
        "repeats": repeats,
        "zones": len(runner.zones),
        "steps": runner.patched.n_steps,
        "n_steps": config.n_steps,
        "n_epochs": config.n_epochs,
    }
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
