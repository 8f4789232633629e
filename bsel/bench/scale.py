"""The whole flow on a large building: logs, selection, refinement and guarded validation, with the runs used.

On RefBldgOutPatientNew2004 (86 VAV zones on 2 air loops, EnergyPlus's prototype) with Chicago weather, loaded by
path: generate 14 days of logs from the building's own controller, select with the library set of the ``site``
objective, then ``validate(..., refine=True, guard=True)`` over January with the search screened on its first
days (``screen_days``) and its end point and the guarded result judged over the whole month. Prints each stage's
wall time and simulations, the saving against the default controller, the CPU, then one JSON line with the runs
of the refinement and the guard against the number of zones, and the total wall time against the target.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from bsel.buildings import get_building
from bsel.buildings.registry import pyenergyplus_data_dir
from bsel.logs import load_logs
from bsel.logs.generate import GenerateConfig, generate_logs
from bsel.policies.sets import default_set, load_library_sets
from bsel.provenance import cpu_model
from bsel.selection import SelectionConfig, select
from bsel.validation import validate

TARGET_S = 900.0
MODEL = "RefBldgOutPatientNew2004_Chicago.idf"
WEATHER = "USA_IL_Chicago-OHare.Intl.AP.725300_TMY3.epw"


def main(days: int = 31, log_days: int = 14, screen_days: int = 7, workers: int = 2, budget: int | None = None) -> dict:
    """Run the flow; ``budget``: the refinement's runs (default: half the zones, so that refinement and guard
    together stay below one run per zone)."""
    data = pyenergyplus_data_dir()
    spec = get_building(data / "model" / MODEL, data / "weather" / WEATHER)
    zones = spec.load().zone_names
    stages: dict[str, float] = {}
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        generate_logs(spec, GenerateConfig(start="01-01", days=log_days), Path(tmp) / "logs.csv", command="bench")
        stages["logs_s"] = time.perf_counter() - t0
        print(f"logs: {log_days} days, {len(zones)} zones, {stages['logs_s']:.1f} s", flush=True)
        logs = load_logs(Path(tmp) / "logs.csv", zones=zones)
    library = load_library_sets([default_set("site")])
    t0 = time.perf_counter()
    selection = select(library, logs, SelectionConfig(), building=spec.key, fingerprint=spec.fingerprint)
    stages["select_s"] = time.perf_counter() - t0
    print(f"selection: {stages['select_s']:.1f} s", flush=True)
    budget = max(1, len(zones) // 2) if budget is None else int(budget)
    t0 = time.perf_counter()
    report = validate(
        spec, selection, library, "01-01", days, None, guard=True, guard_workers=workers, refine=True,
        refine_budget=budget, refine_screen_days=screen_days,
    )  # fmt: skip
    stages["validate_s"] = time.perf_counter() - t0
    total_s = time.perf_counter() - t_all
    refined, guarded = report.refined, report.guarded
    base = report.objective.energy(report.default)
    change = (report.objective.energy(guarded.kpis) - base) / abs(base)
    pick = (report.objective.energy(report.selected) - base) / abs(base)
    print(
        f"validation: {stages['validate_s']:.1f} s; refinement {refined.wall_s:.1f} s for {refined.runs} simulations "
        f"({'converged' if refined.converged else 'budget spent'}, screened on {screen_days} days, from "
        f"{refined.start}); guard {guarded.runs} simulations; pick {100 * pick:+.1f} %, shipped {100 * change:+.1f} % "
        f"site energy, discomfort {guarded.kpis['discomfort_kh']:.2f} K*h (default "
        f"{report.default['discomfort_kh']:.2f}), outdoor air short {guarded.kpis.get('ventilation_short_h', 0):.0f} "
        f"zone-hours (default {report.default.get('ventilation_short_h', 0):.0f}); CPU {cpu_model()}",
        flush=True,
    )
    result = {
        "building": MODEL.removesuffix(".idf"),
        "zones": len(zones),
        "days": days,
        "log_days": log_days,
        "screen_days": screen_days,
        "workers": workers,
        "cpu": cpu_model(),
        **{k: round(v, 1) for k, v in stages.items()},
        "refine_runs": refined.runs,
        "guard_runs": guarded.runs,
        "runs_below_zones": refined.runs + guarded.runs < len(zones),
        "converged": refined.converged,
        "pick_change": round(pick, 4),
        "energy_change": round(change, 4),
        "never_worse": change <= 0,
        "total_s": round(total_s, 1),
        "target_s": TARGET_S,
        "met": total_s <= TARGET_S,
    }
    print(json.dumps(result))
    return result
