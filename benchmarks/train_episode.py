"""Cost of one training episode against the bare simulation of the same month (issue 3 target: ratio <= 2).

Building A, January, all 15 zones in one simulation: a bare run (no callbacks) and one PPO training episode with
the library's settings (actions sampled every step, batched updates of all zones every ``n_steps``), in the same
process. Prints the figures, then one JSON line ``{"ratio": R, ...}``.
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


def main(repeats: int = 2) -> dict:
    from benchmarks.control_loop import bare_run

    torch.set_num_threads(1)
    config = TrainConfig()
    runner = build_runner(get_building(config.building), PatchOptions(start=config.start, days=config.days))
    agent = BatchedPPO(len(runner.zones), _ppo_config(config, RunSpec("base", 0.0, 0)), zone_names=runner.zones)
    controller = TrainingController(agent)
    bare, episode = [], []
    for i in range(repeats):
        bare.append(bare_run(runner))
        t0 = time.perf_counter()
        result = runner.run(controller)
        controller.finish(result.records, runner.zones)
        episode.append(time.perf_counter() - t0)
        print(
            f"repeat {i + 1}: bare {bare[-1]:.2f} s, training episode {episode[-1]:.2f} s "
            f"({agent.n_updates} updates so far)",
            flush=True,
        )
    b, e = statistics.median(bare), statistics.median(episode)
    out = {
        "ratio": round(e / b, 3),
        "bare_s": round(b, 3),
        "episode_s": round(e, 3),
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
