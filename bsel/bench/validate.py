"""A guarded validation of one month: the product's slowest everyday command, against bare simulations.

On B_SF (15 zones), January: select from the sample logs (not timed), then ``validate(..., guard=True)`` with its
default, selected and up to Z + 1 guard runs, next to a bare simulation of the same patched model in the same
process. Prints the figures, then one JSON line with ``guarded_s`` (target: within 120 s on the 2-core
machine), the number of simulations and ``ratio_per_run`` (guarded seconds per simulation / bare seconds).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from bsel.bench.control_loop import bare_run
from bsel.buildings import get_building
from bsel.logs import load_logs
from bsel.policies import DEFAULT_LIBRARY_DIR, PolicyLibrary
from bsel.selection import SelectionConfig, select
from bsel.sim import PatchOptions, build_runner
from bsel.validation import validate

TARGET_S = 120.0


def main(building: str = "B_SF", days: int = 31, workers: int = 2) -> dict:
    spec = get_building(building)
    library = PolicyLibrary.load(DEFAULT_LIBRARY_DIR)
    logs = load_logs(
        Path(DEFAULT_LIBRARY_DIR).parent / "sample_logs" / f"{building}_jan.csv", zones=spec.load().zone_names
    )
    t0 = time.perf_counter()
    selection = select(library, logs, SelectionConfig(), building=spec.key, fingerprint=spec.fingerprint)
    select_s = time.perf_counter() - t0
    print(f"selection: {select_s:.1f} s", flush=True)
    with tempfile.TemporaryDirectory(prefix="bsel-bench-") as work:
        runner = build_runner(spec, PatchOptions(start="01-01", days=days), work)
        bare = bare_run(runner)
    print(f"bare simulation: {bare:.2f} s", flush=True)
    t0 = time.perf_counter()
    report = validate(spec, selection, library, "01-01", days, None, guard=True, guard_workers=workers)
    guarded_s = time.perf_counter() - t0
    runs = 2 + report.guarded.runs
    print(f"guarded validation: {guarded_s:.1f} s for {runs} simulations ({report.guarded.wall_s:.1f} s in the guard)")
    result = {
        "building": building,
        "days": days,
        "workers": workers,
        "guarded_s": round(guarded_s, 2),
        "guard_s": round(report.guarded.wall_s, 2),
        "simulations": runs,
        "bare_s": round(bare, 3),
        "ratio_per_run": round(guarded_s / runs / bare, 3),
        "target_s": TARGET_S,
        "met": guarded_s <= TARGET_S,
    }
    print(json.dumps(result))
    return result
