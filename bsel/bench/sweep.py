"""Ray sweep scaling and the cost of one policy run: a ground-truth sweep of 8 policies (all-zones protocol,
B_Denver, a 2-day period unless ``--start`` / ``--days`` say otherwise) with 1 and then 2 Ray workers, each with a
fresh results store and a fresh local Ray.

The policies are the first 8 of ``policy_library/`` when it has that many, else 8 seeded random policies (the
sweep's cost is the simulations, not the policies). Before timing, every worker runs one warm-up task that
imports EnergyPlus and bsel (a once-per-process cost that a long sweep amortises); the timed part is the whole
:func:`bsel.experiments.ground_truth.ground_truth` call: building the runners in the workers, the simulations,
and the driver writing runs and values to DuckDB. Then, in the driver, one policy run against a bare simulation
of the same patched model and period (no callbacks, no variable requests: :func:`bsel.bench.control_loop.bare_run`).
Prints the figures, then one JSON line ``{"workers_1_s": .., "workers_2_s": ..,
"speedup": .., "bare_s": .., "ratio_per_run": .., ...}``.

Targets: ``speedup >= 1.8`` on a quiet 2-core machine (other processes on the cores lower it), and
``ratio_per_run <= 2``: one ground-truth task as a worker runs it (patch the model, simulate under the policy,
every zone's KPIs), median of 3, against the bare simulation, median of 3, interleaved in this process so that
both see the same machine. ``sweep_ratio_1_worker`` is the same for the timed 1-worker sweep (Ray and the
store's writes included).
"""

from __future__ import annotations

import json
import os
import statistics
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

    from bsel.bench.control_loop import bare_run
    from bsel.buildings import get_building
    from bsel.experiments.ground_truth import ground_truth
    from bsel.parallel import ray_session
    from bsel.sim import PatchOptions, build_runner
    from bsel.store import ResultsStore
    from bsel.validation.sweeps import SimTask, simulate_task, stack_policies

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
        # one ground-truth task as a worker runs it, interleaved with bare runs of the same model and period
        runner = build_runner(spec, PatchOptions(start=start, days=days), tmp / "bare")
        state, ids = stack_policies(library.bank, [0])
        task = SimTask(
            key="bench", spec=spec, start=start, days=days, assignment=dict.fromkeys(runner.zones, 0),
            policies=state, policy_ids=ids,
        )  # fmt: skip
        simulate_task(task)  # warm-up: EnergyPlus loaded, the policy code imported
        bare_s, task_s = [], []
        for _ in range(3):
            bare_s.append(bare_run(runner))
            t0 = time.perf_counter()
            simulate_task(task)
            task_s.append(time.perf_counter() - t0)
        bare, one_run = statistics.median(bare_s), statistics.median(task_s)
    per_run = times[1] / policies
    print(
        f"one policy run in this process {one_run:.2f} s against the bare simulation of the same model and "
        f"period {bare:.2f} s (medians of 3, interleaved): {one_run / bare:.2f}x; in the 1-worker sweep "
        f"{per_run:.2f} s per run ({per_run / bare:.2f}x)",
        flush=True,
    )
    result = {
        "workers_1_s": round(times[1], 3),
        "workers_2_s": round(times[2], 3),
        "speedup": round(times[1] / times[2], 3),
        "bare_s": round(bare, 3),
        "run_s": round(one_run, 3),
        "ratio_per_run": round(one_run / bare, 3),
        "sweep_per_run_s": round(per_run, 3),
        "sweep_ratio_1_worker": round(per_run / bare, 3),
        "sweep_ratio_2_workers": round(2 * times[2] / policies / bare, 3),
        "policies": policies,
        "start": start,
        "days": days,
        "cpus": os.cpu_count(),
        "load_avg_1min": round(os.getloadavg()[0], 2),
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
