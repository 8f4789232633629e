"""Ray sweep scaling: a ground-truth sweep of 8 policies (all-zones protocol, B_Denver, a 2-day period) with 1 and
then 2 Ray workers, each with a fresh results store and a fresh local Ray.

The policies are the first 8 of ``policy_library/`` when it has that many, else 8 seeded random policies (the
sweep's cost is the simulations, not the policies). Before timing, every worker runs one warm-up task that
imports EnergyPlus and bsel (a once-per-process cost that a long sweep amortises); the timed part is the whole
:func:`bsel.experiments.ground_truth.ground_truth` call: building the runners in the workers, the simulations,
and the driver writing runs and values to DuckDB. Prints the figures, then one JSON line
``{"workers_1_s": .., "workers_2_s": .., "speedup": ..}`` (target speedup >= 1.8 on a quiet 2-core machine:
other processes on the cores lower it).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path


def _warm(_: int) -> int:
    """Import what a simulation task needs (run once per worker before timing)."""
    import time as _time

    import bsel.sim  # noqa: F401
    import bsel.validation.sweeps  # noqa: F401
    from bsel.sim.runner import energyplus_api

    energyplus_api()
    _time.sleep(0.5)  # long enough that the warm-up tasks spread over all workers
    return os.getpid()


def _library(n: int, library_dir: str | os.PathLike | None, tmp: Path):
    import numpy as np
    import torch

    from bsel.policies import LibraryError, PolicyLibrary, ZonePolicy, save_run

    try:
        lib = PolicyLibrary.load(library_dir) if library_dir else PolicyLibrary.load()
        if len(lib.ids) >= n:
            return lib, f"first {n} of {lib.directory} ({len(lib.ids)} policies)"
    except LibraryError:
        pass
    policies = []
    for i in range(n):
        pol = ZonePolicy(generator=torch.Generator().manual_seed(i))
        pol.set_obs_stats(np.array([0.0, 100.0, 12.0, 30.0, 21.0, 0.5]), np.array([100.0, 1e4, 50.0, 200.0, 4.0, 0.25]))
        policies.append(pol)
    rows = [
        {"zone": "Core_mid", "variant": "base", "diversity_weight": 0.0, "seed": i, "episodes": 0, "final_return": 0.0}
        for i in range(n)
    ]
    states = np.zeros((n, 4, 6), dtype=np.float32)
    save_run(tmp / "library", "bench", policies, rows, states, command="bsel/bench/sweep.py", git_commit="bench")
    return PolicyLibrary.load(tmp / "library"), f"{n} seeded random policies"


def main(policies: int = 8, days: int = 2, start: str = "01-03", library_dir: str | None = None) -> dict:
    import ray

    from bsel.buildings import get_building
    from bsel.experiments.ground_truth import ground_truth
    from bsel.store import ResultsStore
    from bsel.validation.sweeps import ray_session

    if ray.is_initialized():
        ray.shutdown()
    spec = get_building("B_Denver")
    times: dict[int, float] = {}
    with tempfile.TemporaryDirectory(prefix="bsel-bench-sweep-") as tmp:
        tmp = Path(tmp)
        library, what = _library(policies, library_dir, tmp)
        print(f"ground-truth sweep: {what}, B_Denver {start} + {days} d, all-zones protocol", flush=True)
        for workers in (1, 2):
            store = ResultsStore(tmp / f"workers{workers}.duckdb")
            with ray_session(workers):
                warm = ray.remote(num_cpus=1)(_warm)
                pids = set(ray.get([warm.remote(i) for i in range(workers)]))
                t0 = time.perf_counter()
                res = ground_truth(
                    spec,
                    library,
                    start,
                    days,
                    "all-zones",
                    "heating",
                    policies=policies,
                    workers=workers,
                    store=store,
                    progress=False,
                )
                times[workers] = time.perf_counter() - t0
            assert res.n_run == policies and res.n_failed == 0, res.summary()
            print(
                f"{workers} worker(s) ({len(pids)} warm process(es)): {times[workers]:.2f} s for {res.n_run} runs "
                f"({times[workers] / res.n_run:.2f} s of wall time per run)",
                flush=True,
            )
    result = {
        "workers_1_s": round(times[1], 3),
        "workers_2_s": round(times[2], 3),
        "speedup": round(times[1] / times[2], 3),
        "policies": policies,
        "days": days,
        "cpus": os.cpu_count(),
        "load_avg_1min": round(os.getloadavg()[0], 2),
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
