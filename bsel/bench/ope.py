"""OPE over the whole library: every zone of B_Denver's January logs, all five methods, batched vs. per-policy loop.

T: :func:`bsel.ope.rank_zone` with all of :data:`bsel.ope.METHODS` on a bank of ``policies`` policies (default 960,
the library doubled: the library's policies repeated while it has fewer), for every zone of
``sample_logs/B_Denver_jan.csv`` (200 bootstrap resamples; behaviour model, actor/critic passes and the GN*/SNIP*
backward pass shared across methods, as the app and the selection use it).
L: the same work as a straightforward loop over policies, each ``rank_zone(METHODS, bank.subset([i]), data)``. The
loop runs on the first ``loop_policies`` policies with one torch thread (its best setting: its operations are too
small for two) and is extrapolated linearly to the whole bank when the bank is larger (the JSON says so in
``loop_extrapolated_from``).

Threads: ``threads`` torch threads (default 2, for an idle 2-core machine); :func:`bsel.ope.rank_zone` splits the
bank into one block of policies per thread. While another process keeps a core busy (EnergyPlus runs, library
training), use ``--threads 1``: two threads then wait for each other on the busy core and the wall time exceeds
the one-thread time (on the 2-core development machine, 960 policies, with another job's two Ray workers running:
14-23 s with 2 threads vs 11-16 s with 1 at a load average of 3-5; 26-30 s vs 14-16 s at ~8). The JSON has the
1-minute load average and the CPU seconds, to read the wall times by.

Prints the figures, then, last, one JSON line ``{"n_policies", "n_zones", "methods", "threads", "total_s",
"loop_s", "speedup", ...}`` (wall seconds).
Target on the 2-core development machine: T < 10 s for 960 policies, speedup >= 20.

    python -m bsel.bench.ope [--library DIR] [--policies 960] [--threads 2] [--loop-policies 32]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import torch

from bsel.bench import checkout_root
from bsel.logs import load_logs, to_arrays
from bsel.ope import METHODS, rank_zone
from bsel.policies import PolicyBank
from bsel.policies.library import DEFAULT_LIBRARY_DIR, LibraryError, PolicyLibrary

ROOT = checkout_root()
LOGS = ROOT / "sample_logs" / "B_Denver_jan.csv"
#: Below this many policies the library is too small to stand for the real one (~480); the output says so.
MIN_POLICIES = 100
#: Default bank size: the shipped library (480) doubled.
POLICIES = 960
#: Default torch threads: both cores of an idle 2-core machine (see the module docstring for a busy one).
THREADS = 2


def _bank(library_dir, n_policies: int | None) -> tuple[PolicyBank, int, list[str]]:
    """The library's bank, repeated or cut to ``n_policies`` (None or 0: as it is)."""
    notes: list[str] = []
    try:
        lib = PolicyLibrary.load(library_dir)
        bank, n_lib = lib.bank, len(lib)
    except LibraryError as exc:
        raise SystemExit(f"cannot load the policy library: {exc}") from exc
    if n_lib < MIN_POLICIES:
        notes.append(f"the library in {library_dir} has only {n_lib} policies (< {MIN_POLICIES}): still being trained?")
    if n_policies and n_lib < n_policies:
        reps = -(-n_policies // n_lib)
        bank = PolicyBank.concat([bank] * reps).subset(slice(0, n_policies))
        notes.append(f"the bank is padded to {n_policies} policies by repeating the library's {n_lib}")
    elif n_policies and n_lib > n_policies:
        bank = bank.subset(slice(0, n_policies))
        notes.append(f"the bank is the first {n_policies} of the library's {n_lib} policies")
    return bank, n_lib, notes


def main(
    library_dir: str | os.PathLike = DEFAULT_LIBRARY_DIR,
    *,
    logs: str | os.PathLike = LOGS,
    policies: int | None = POLICIES,
    threads: int | None = None,
    loop_policies: int = 32,
    n_bootstrap: int = 200,
) -> dict:
    """Run the benchmark and print the figures and the JSON line; returns the JSON dict.

    Parameters
    ----------
    library_dir : the policy library (default ``policy_library/``).
    logs : the logs (default ``sample_logs/B_Denver_jan.csv``).
    policies : bank size; the library's policies are repeated up to it, or the first ones taken (None or 0: the
        library as it is). Default 960.
    threads : torch threads (default 2; 1 while another process keeps a core busy, see the module docstring).
    loop_policies : the per-policy loop runs on this many policies and is extrapolated to the bank.
    n_bootstrap : bootstrap resamples of the value estimators.
    """
    n_threads = int(threads) if threads else THREADS
    torch.set_num_threads(n_threads)
    bank, n_lib, notes = _bank(library_dir, policies)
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
    torch.set_num_threads(1)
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
    torch.set_num_threads(n_threads)
    msg = f"per-policy loop: {loop_sub:.3f} s for {n_loop} policies"
    if n_loop < p:
        msg += f", extrapolated to {p}: {loop:.3f} s"
    print(msg + f"; largest relative difference to the batched scores {worst:.2e}", flush=True)

    result: dict = {
        "n_policies": p,
        "n_zones": len(zones),
        "methods": len(METHODS),
        "threads": n_threads,
        "total_s": round(total, 3),
        "loop_s": round(loop, 3),
        "speedup": round(loop / total, 1),
        "total_cpu_s": round(total_cpu, 3),
        "loop_cpu_s": round(loop_cpu, 3),
        "loop_threads": 1,
        "load_avg_1m": round(load, 2),
        "max_rel_diff_vs_loop": float(f"{worst:.3g}"),
    }
    if n_loop < p:
        result["loop_extrapolated_from"] = n_loop
    if n_lib < MIN_POLICIES or p != n_lib:
        result["library_policies"] = n_lib
    if notes:
        result["note"] = "; ".join(notes)
    print(json.dumps(result), flush=True)
    return result


def cli(argv: list[str] | None = None) -> dict:
    """``python -m bsel.bench.ope``: :func:`main` with command-line options."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY_DIR), help="policy library folder")
    parser.add_argument("--logs", default=str(LOGS), help="BMS logs (CSV)")
    parser.add_argument(
        "--policies",
        type=int,
        default=POLICIES,
        help=f"bank size, the library repeated or cut to it (0: as it is; default {POLICIES})",
    )
    parser.add_argument(
        "--threads", type=int, default=THREADS, help=f"torch threads (default {THREADS}; 1 on a busy machine)"
    )
    parser.add_argument("--loop-policies", type=int, default=32, help="policies timed in the per-policy loop")
    parser.add_argument("--bootstrap", type=int, default=200, help="bootstrap resamples")
    a = parser.parse_args(argv)
    return main(a.library, logs=a.logs, policies=a.policies, threads=a.threads, loop_policies=a.loop_policies,
                n_bootstrap=a.bootstrap)  # fmt: skip


if __name__ == "__main__":
    cli()
