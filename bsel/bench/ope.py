"""OPE over the whole library: every zone of a building's logs, all five methods, batched vs. per-policy loop.

T: :func:`bsel.ope.rank_zones` with all of :data:`bsel.ope.METHODS` on a bank of ``policies`` policies (default 960,
the library doubled: the library's policies repeated while it has fewer), for every zone of the logs (200 bootstrap
resamples; behaviour model, actor/critic passes and the GN*/SNIP* backward pass shared across methods, as the app
and the selection use it), one zone per thread.
L: the same work as a straightforward loop over policies, each ``rank_zone(METHODS, bank.subset([i]), data)``. The
loop runs on the first ``loop_policies`` policies with one torch thread and is extrapolated linearly to the whole
bank (the JSON says so in ``loop_extrapolated_from``); by default it makes about 480 (policy, zone) calls whatever
the number of zones (32 policies on 15 zones, 5 on 86).

Logs. By default ``sample_logs/B_Denver_jan.csv`` (15 zones, ~750 logged rows each). With ``zones=n`` the first n
zones: of those logs when they have n, else of the 86-zone DOE reference outpatient building
(``RefBldgOutPatientNew2004_Chicago`` of EnergyPlus's example files, Chicago TMY3, 14 days from January 1st, default
controller, ~1100 rows a zone: its air loops run day and night), whose logs are generated with EnergyPlus on first
use (``bsel logs generate``'s function, a few minutes) and kept in ``.bsel_cache/bench_ope/`` of the checkout.

Floor. The forward and backward passes of the gradient proxies are most of the arithmetic: per policy and logged
row, the actor and critic forward (``2 (6 H + H^2 + H)`` FLOP each, H = 64 hidden units) and the actor's backward
to its weights (``2 (H + H^2 + H^2 + 6 H)``), 35 kFLOP in all, in float32. The stated floor is those FLOPs over
``threads`` times the single-core float32 GFLOP/s of the dominant product (``[64, 64] @ [64, N]``, batched over
policies) measured in the same run; ``ratio_to_floor`` is T over it (the activations, the value estimators and the
zone-level pieces are on top of it).

Threads: ``threads`` zones are scored at once, each by a thread of its own with one torch thread (default 2, for an
idle 2-core machine). While another process keeps a core busy, use ``--threads 1``. The JSON has the 1-minute
load average and the CPU seconds, to read the wall times by.

Prints the CPU, the figures and the time of each stage, then, last, one JSON line ``{"n_policies", "n_zones",
"methods", "threads", "total_s", "loop_s", "speedup", ...}`` (wall seconds).

    python -m bsel.bench.ope [--library DIR] [--zones N] [--policies 960] [--threads 2] [--loop-policies N]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from bsel.bench import checkout_root
from bsel.logs import load_logs, to_arrays
from bsel.ope import METHODS, rank_zone, rank_zones
from bsel.policies import PolicyBank
from bsel.policies.library import DEFAULT_LIBRARY_DIR, LibraryError, PolicyLibrary
from bsel.provenance import cpu_model

ROOT = checkout_root()
LOGS = ROOT / "sample_logs" / "B_Denver_jan.csv"
#: Where the generated logs of the large building are kept (git-ignored).
CACHE_DIR = ROOT / ".bsel_cache" / "bench_ope"
#: The large building: EnergyPlus example model and weather file (pyenergyplus data), 86 VAV zones.
LARGE_MODEL = "RefBldgOutPatientNew2004_Chicago.idf"
LARGE_WEATHER = "USA_IL_Chicago-OHare.Intl.AP.725300_TMY3.epw"
LARGE_START, LARGE_DAYS = "01-01", 14
#: Below this many policies the library is too small to stand for the real one (~480); the output says so.
MIN_POLICIES = 100
#: Default bank size: the shipped library (480) doubled.
POLICIES = 960
#: Default threads: both cores of an idle 2-core machine (see the module docstring for a busy one).
THREADS = 2
#: (policy, zone) calls of the per-policy loop by default.
LOOP_CALLS = 480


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


def large_building_logs(cache_dir: str | os.PathLike = CACHE_DIR, days: int = LARGE_DAYS) -> tuple[Path, float]:
    """The 86-zone outpatient building's logs of ``days`` days from January 1st (CSV path), generated with
    EnergyPlus unless already in ``cache_dir`` for the same model and weather file; also the seconds spent
    generating them (0 when cached)."""
    from bsel.buildings.registry import get_building, pyenergyplus_data_dir
    from bsel.logs.generate import GenerateConfig, generate_logs, sidecar_mismatch

    data = pyenergyplus_data_dir()
    spec = get_building(data / "model" / LARGE_MODEL, data / "weather" / LARGE_WEATHER)
    path = Path(cache_dir) / f"{Path(LARGE_MODEL).stem}_{LARGE_START}_{days}d.csv"
    if path.exists() and path.with_suffix(".json").exists() and sidecar_mismatch(path, spec) is None:
        return path, 0.0
    print(f"generating the logs of {LARGE_MODEL} ({days} days from {LARGE_START}) with EnergyPlus", flush=True)
    t0 = time.perf_counter()
    generate_logs(spec, GenerateConfig(start=LARGE_START, days=days), path, command="python -m bsel.bench.ope")
    return path, time.perf_counter() - t0


def gradient_pass_flops(bank: PolicyBank, rows: int) -> float:
    """FLOPs of the products of the actor and critic forward and the actor backward (GN*/SNIP*) of ``bank`` on
    ``rows`` logged rows (the products only; see the module docstring)."""
    t = bank.tensors
    h, d = t["actor_w2"].shape[1], t["actor_w1"].shape[2]
    forward = 2 * 2 * (d * h + h * h + h)  # actor and critic
    backward = 2 * (h + h * h + h * h + d * h)  # dW3, dW2, W2^T g, dW1
    return float(len(bank)) * rows * (forward + backward)


def matmul_gflops(rows: int, hidden: int = 64, batch: int = 10, repeats: int = 20) -> float:
    """Single-core float32 GFLOP/s of ``[batch, H, H] @ [batch, H, rows]`` (the dominant product of the gradient
    pass), the best of ``repeats`` timings, with one torch thread (the caller's setting is restored)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        gen = torch.Generator().manual_seed(0)
        w = torch.randn(batch, hidden, hidden, generator=gen)
        x = torch.randn(batch, hidden, max(rows, 1), generator=gen)
        out = torch.empty_like(x)
        torch.bmm(w, x, out=out)
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            torch.bmm(w, x, out=out)
            best = min(best, time.perf_counter() - t0)
    finally:
        torch.set_num_threads(before)
    return 2.0 * batch * hidden * hidden * x.shape[2] / best / 1e9


def _logs_for(logs, zones: int | None, cache_dir):
    """``(table, path, zone names, generation seconds, notes)`` of the logs to score (see the module docstring)."""
    path = Path(logs)
    table = load_logs(path)
    names = list(table.zones)
    if zones is None:
        return table, path, names, 0.0, []
    if isinstance(zones, bool) or not isinstance(zones, int) or zones < 1:
        raise ValueError(f"zones must be None or an int >= 1, got {zones!r}")
    if zones <= len(names):
        return table, path, names[:zones], 0.0, []
    big_path, gen_s = large_building_logs(cache_dir)
    big = load_logs(big_path)
    big_names = list(big.zones)
    if zones > len(big_names):
        raise ValueError(f"zones={zones}: the largest building's logs ({big_path.name}) have {len(big_names)} zones")
    note = f"{zones} zones asked, {path.name} has {len(names)}: the logs of {LARGE_MODEL} ({len(big_names)} zones)"
    return big, big_path, big_names[:zones], gen_s, [note]


def main(
    library_dir: str | os.PathLike = DEFAULT_LIBRARY_DIR,
    *,
    logs: str | os.PathLike = LOGS,
    zones: int | None = None,
    policies: int | None = POLICIES,
    threads: int | None = None,
    loop_policies: int | None = None,
    n_bootstrap: int = 200,
    cache_dir: str | os.PathLike = CACHE_DIR,
) -> dict:
    """Run the benchmark and print the figures and the JSON line; returns the JSON dict.

    Parameters
    ----------
    library_dir : the policy library (default ``policy_library/``).
    logs : the logs (default ``sample_logs/B_Denver_jan.csv``).
    zones : None: every zone of ``logs``; n: the first n zones of ``logs``, or of the 86-zone outpatient building's
        logs (generated on first use into ``cache_dir``) when ``logs`` has fewer.
    policies : bank size; the library's policies are repeated up to it, or the first ones taken (None or 0: the
        library as it is). Default 960.
    threads : zones scored at once, one torch thread each (default 2; 1 while another process keeps a core busy).
    loop_policies : the per-policy loop runs on this many policies and is extrapolated to the bank (default:
        ``480 // zones``, at least 1).
    n_bootstrap : bootstrap resamples of the value estimators.
    cache_dir : where the large building's generated logs are kept.
    """
    n_threads = int(threads) if threads else THREADS
    stages: dict[str, float] = {}
    print(f"CPU: {cpu_model()} ({os.cpu_count()} logical CPUs)", flush=True)
    bank, n_lib, notes = _bank(library_dir, policies)
    t0 = time.perf_counter()
    table, path, zone_names, gen_s, log_notes = _logs_for(logs, zones, cache_dir)
    notes += log_notes
    if gen_s:
        stages["generate_logs"] = gen_s
    data = [to_arrays(table, z) for z in zone_names]
    stages["load_logs"] = time.perf_counter() - t0 - gen_s
    rows = int(sum(len(d.actions) for d in data))
    p = len(bank)
    for n in notes:
        print("note:", n, flush=True)
    print(f"{p} policies, {len(data)} zones of {path.name} ({rows} logged rows), methods {METHODS}, "
          f"threads {n_threads}", flush=True)  # fmt: skip

    kw = dict(n_bootstrap=n_bootstrap, random_state=0)
    t1 = time.perf_counter()
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    rank_zone(METHODS, bank.subset(slice(0, min(p, 8))), data[0], **kw)  # warm-up (lazy torch init)
    stages["warm_up"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    gflops_1core = matmul_gflops(int(round(rows / len(data))), bank.tensors["actor_w2"].shape[1])
    stages["calibrate_matmul"] = time.perf_counter() - t1

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    t1, c1 = time.perf_counter(), time.process_time()
    batched = rank_zones(METHODS, bank, data, workers=n_threads, **kw)
    total, total_cpu = time.perf_counter() - t1, time.process_time() - c1
    stages["score"] = total
    flops = gradient_pass_flops(bank, rows)
    floor = flops / (gflops_1core * 1e9 * min(n_threads, len(data)))
    print(
        f"batched: {total:.3f} s ({total_cpu:.3f} s CPU) for {p} policies x {len(data)} zones x {len(METHODS)} methods"
        f"; {total / len(data):.3f} s a zone",
        flush=True,
    )
    print(
        f"floor: {flops / 1e9:.0f} GFLOP of forward/backward products at {gflops_1core:.1f} GFLOP/s a core"
        f" (measured now) x {min(n_threads, len(data))} = {floor:.3f} s; measured / floor = {total / floor:.2f}",
        flush=True,
    )

    n_loop = min(p, max(1, int(loop_policies) if loop_policies else LOOP_CALLS // len(data)))
    t1, c1 = time.perf_counter(), time.process_time()
    worst = 0.0
    for z, d in zip(zone_names, data, strict=True):
        ref = batched[batched["zone"] == z].pivot(index="policy_index", columns="method", values="score")
        for i in range(n_loop):
            one = rank_zone(METHODS, bank.subset([i]), d, **kw)
            s = one.set_index("method")["score"][list(METHODS)].to_numpy()
            r = ref.loc[i, list(METHODS)].to_numpy()
            worst = max(worst, float(np.max(np.abs(s - r) / (np.abs(r) + 1e-12))))
    loop_sub, loop_cpu = time.perf_counter() - t1, (time.process_time() - c1) * p / n_loop
    stages["loop"] = loop_sub
    torch.set_num_threads(before)
    loop = loop_sub * p / n_loop
    msg = f"per-policy loop: {loop_sub:.3f} s for {n_loop} policies"
    if n_loop < p:
        msg += f", extrapolated to {p}: {loop:.3f} s"
    print(msg + f"; largest relative difference to the batched scores {worst:.2e}", flush=True)
    print("stages (wall s): " + ", ".join(f"{k} {v:.3f}" for k, v in stages.items()), flush=True)

    result: dict = {
        "n_policies": p,
        "n_zones": len(data),
        "rows": rows,
        "logs": path.name,
        "methods": len(METHODS),
        "threads": n_threads,
        "cpu": cpu_model(),
        "total_s": round(total, 3),
        "loop_s": round(loop, 3),
        "speedup": round(loop / total, 1),
        "total_cpu_s": round(total_cpu, 3),
        "loop_cpu_s": round(loop_cpu, 3),
        "loop_threads": 1,
        "load_avg_1m": round(load, 2),
        "max_rel_diff_vs_loop": float(f"{worst:.3g}"),
        "gflop": float(f"{flops / 1e9:.4g}"),
        "matmul_gflops_1core": float(f"{gflops_1core:.4g}"),
        "floor_s": float(f"{floor:.4g}"),
        "ratio_to_floor": float(f"{total / floor:.4g}"),
        "stages_s": {k: round(v, 3) for k, v in stages.items()},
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
        "--zones",
        type=int,
        default=None,
        help="the first N zones (more than the logs have: the 86-zone outpatient building, generated once)",
    )
    parser.add_argument(
        "--policies",
        type=int,
        default=POLICIES,
        help=f"bank size, the library repeated or cut to it (0: as it is; default {POLICIES})",
    )
    parser.add_argument(
        "--threads", type=int, default=THREADS, help=f"zones scored at once (default {THREADS}; 1 on a busy machine)"
    )
    parser.add_argument("--loop-policies", type=int, default=None, help="policies timed in the per-policy loop")
    parser.add_argument("--bootstrap", type=int, default=200, help="bootstrap resamples")
    a = parser.parse_args(argv)
    return main(a.library, logs=a.logs, zones=a.zones, policies=a.policies, threads=a.threads,
                loop_policies=a.loop_policies, n_bootstrap=a.bootstrap)  # fmt: skip


if __name__ == "__main__":
    cli()
