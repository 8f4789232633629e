"""The default flow's refinement on one building and month: its simulations and wall time against the target.

On B_SF (15 zones), January: select from the sample logs with the library set of the ``site`` objective (timed),
then ``validate(..., refine=True, guard=True)``: the default and selected runs, the refinement's starts and
descents, the guard. Prints each stage's wall time and simulations, the saving against the default controller,
the CPU, then one JSON line with ``refine_s`` (target: within 600 s on the 2-core machine) and ``runs``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from bsel.buildings import get_building
from bsel.logs import load_logs
from bsel.policies.sets import default_set, load_library_sets
from bsel.provenance import REPO_ROOT, cpu_model
from bsel.selection import SelectionConfig, select
from bsel.validation import validate

TARGET_S = 600.0


def main(building: str = "B_SF", days: int = 31, workers: int = 2, budget: int = 300) -> dict:
    spec = get_building(building)
    library = load_library_sets([default_set("site")])
    logs = load_logs(Path(REPO_ROOT) / "sample_logs" / f"{building}_jan.csv", zones=spec.load().zone_names)
    t0 = time.perf_counter()
    selection = select(library, logs, SelectionConfig(), building=spec.key, fingerprint=spec.fingerprint)
    select_s = time.perf_counter() - t0
    print(f"selection: {select_s:.1f} s", flush=True)
    t0 = time.perf_counter()
    report = validate(
        spec, selection, library, "01-01", days, None, guard=True, guard_workers=workers, refine=True,
        refine_budget=budget,
    )  # fmt: skip
    validate_s = time.perf_counter() - t0
    refined, guarded = report.refined, report.guarded
    base = report.objective.energy(report.default)
    change = (report.objective.energy(guarded.kpis) - base) / abs(base)
    print(
        f"validation: {validate_s:.1f} s; refinement {refined.wall_s:.1f} s for {refined.runs} simulations "
        f"({'converged' if refined.converged else 'budget spent'}, from {refined.start}); guard {guarded.runs} "
        f"simulations; shipped: {100 * change:+.1f} % site energy, discomfort {guarded.kpis['discomfort_kh']:.2f} "
        f"K*h (default {report.default['discomfort_kh']:.2f}); CPU {cpu_model()}",
        flush=True,
    )
    result = {
        "building": building,
        "days": days,
        "workers": workers,
        "cpu": cpu_model(),
        "select_s": round(select_s, 2),
        "validate_s": round(validate_s, 2),
        "refine_s": round(refined.wall_s, 2),
        "runs": refined.runs,
        "guard_runs": guarded.runs,
        "zones": len(report.assignment),
        "converged": refined.converged,
        "energy_change": round(change, 4),
        "target_s": TARGET_S,
        "met": refined.wall_s <= TARGET_S,
    }
    print(json.dumps(result))
    return result
