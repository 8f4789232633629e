"""OPE over the whole library: every zone of B_Denver's January logs, all five methods, batched vs. per-policy loop.

T: :func:`bsel.ope.rank_zone` with all of :data:`bsel.ope.METHODS` on the whole bank, for every zone of
``sample_logs/B_Denver_jan.csv`` (200 bootstrap resamples; behaviour model, actor/critic passes and the GN*/SNIP*
backward pass shared across methods, as the app and the selection use it).
L: the same work as a straightforward loop over policies, each ``rank_zone(METHODS, bank.subset([i]), data)``. The
loop runs on the first ``loop_policies`` policies and is extrapolated linearly to the whole bank when the bank is
larger (the JSON says so in ``loop_extrapolated_from``).

Prints the figures, then, last, one JSON line ``{"policies", "zones", "methods", "total_s", "loop_s", "speedup", ...}``
(wall seconds; also the CPU seconds of this process, the torch threads and the 1-minute load average, because the
development machine is shared with the library training job and wall times swing with its load).
Targets on the 2-core development machine: T < 10 s for ~480 policies, speedup >= 20.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from bsel.logs import load_logs, to_arrays
from bsel.ope import METHODS, rank_zone
from bsel.policies import PolicyBank
from bsel.policies.library import DEFAULT_LIBRARY_DIR, LibraryError, PolicyLibrary

ROOT = Path(__file__).resolve().parents[1]
LOGS = ROOT / "sample_logs" / "B_Denver_jan.csv"
#: Below this many policies the library is too small to stand for the real one (~480); the output says so.
MIN_POLICIES = 100


def _bank(library_dir, pad_to: int | None) -> tuple[PolicyBank, int, list[str]]:
    notes: list[str] = []
    try:
        lib = PolicyLibrary.load(library_dir)
        bank, n_lib = lib.bank, len(lib)
    except LibraryError as exc:
        raise SystemExit(f"cannot load the policy library: {exc}") from exc
    if n_lib < MIN_POLICIES:
        notes.append(f"the library in {library_dir} has only {n_lib} policies (< {MIN_POLICIES}): still being trained?")
    if pad_to is not None and n_lib < pad_to:
        reps = -(-pad_to // n_lib)
        bank = PolicyBank.concat([bank] * reps).subset(slice(0, pad_to))
        notes.append(f"the bank is padded to {pad_to} policies by repeating the library's {n_lib}")
    return bank, n_lib, notes


def main(
    library_dir: str | os.PathLike = DEFAULT_LIBRARY_DIR,
    *,
    logs: str | os.PathLike = LOGS,
    threads: int | None = None,
    loop_policies: int = 32,
    pad_to: int | None = None,
    n_bootstrap: int = 200,
) -> dict:
    """Run the benchmark and print the figures and the JSON line; returns the JSON dict.

    Parameters
    ----------
    library_dir : the policy library (default ``policy_library/``).
    logs : the logs (default ``sample_logs/B_Denver_jan.csv``).
    threads : torch intra-op threads (default 1: while the library training job keeps both cores busy, two
        OpenMP threads wait for each other on the busy core; measured up to 20x slower wall time than one).
    loop_policies : the per-policy loop runs on this many policies and is extrapolated to the bank.
    pad_to : repeat the library's policies up to this many (to time a full-size bank while it is being trained).
    n_bootstrap : bootstrap resamples of the value estimators.
    """
    n_threads = threads if threads is not None else 1
    torch.set_num_threads(n_threads)
    bank, n_lib, notes = _bank(library_dir, pad_to)
    table = load_logs(logs)
    zones = list(table.zones)
    data = {z: to_arrays(table, z) for z in zones}
    p = len(bank)
    for n in notes:
        print("note:", n, flush=True)
    print(f"{p} policies, {len(zones)} zones, methods {METHODS}, torch threads {n_threads}", flush=True)

    kw = dict(n_bootstrap=n_bootstrap, random_state=0)
    rank_zone(METHODS, bank.subset(slice(0, min(p, 8))), data[zones[0]], **kw)  # warm-up (lazy torch init)

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    t0, c0 = time.perf_counter(), time.process_time()
    batched = {}
    for z in zones:
        tz = time.perf_counter()
        batched[z] = rank_zone(METHODS, bank, data[z], **kw)
        print(f"  {z:<20} {len(data[z].actions):5d} rows  {time.perf_counter() - tz:6.3f} s", flush=True)
    total, total_cpu = time.perf_counter() - t0, time.process_time() - c0
    print(
        f"batched: {total:.3f} s ({total_cpu:.3f} s CPU) for {p} policies x {len(zones)} zones"
        f" x {len(METHODS)} methods",
        flush=True,
    )

    n_loop = min(p, max(1, int(loop_policies)))
    t0, c0 = time.perf_counter(), time.process_time()
    worst = 0.0
    for z in zones:
        ref = batched[z].pivot(index="policy_index", columns="method", values="score")
        for i in range(n_loop):
            one = rank_zone(METHODS, bank.subset([i]), data[z], **kw)
            s = one.set_index("method")["score"]
            worst = max(worst, float(np.max(np.abs(s[list(METHODS)].to_numpy() - ref.loc[i, list(METHODS)].to_numpy())
                                            / (np.abs(ref.loc[i, list(METHODS)].to_numpy()) + 1e-12))))  # fmt: skip
    loop_sub, loop_cpu = time.perf_counter() - t0, (time.process_time() - c0) * p / n_loop
    loop = loop_sub * p / n_loop
    msg = f"per-policy loop: {loop_sub:.3f} s for {n_loop} policies"
    if n_loop < p:
        msg += f", extrapolated to {p}: {loop:.3f} s"
    print(msg + f"; largest relative difference to the batched scores {worst:.2e}", flush=True)

    result: dict = {
        "policies": p,
        "zones": len(zones),
        "methods": len(METHODS),
        "total_s": round(total, 3),
        "loop_s": round(loop, 3),
        "speedup": round(loop / total, 1),
        "total_cpu_s": round(total_cpu, 3),
        "loop_cpu_s": round(loop_cpu, 3),
        "torch_threads": n_threads,
        "load_avg_1m": round(load, 2),
    }
    if n_loop < p:
        result["loop_extrapolated_from"] = n_loop
    if n_lib < MIN_POLICIES or p != n_lib:
        result["library_policies"] = n_lib
    if notes:
        result["note"] = "; ".join(notes)
    print(json.dumps(result), flush=True)
    return result


if __name__ == "__main__":
    main()
