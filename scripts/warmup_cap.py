"""Print what capping EnergyPlus's warm-up changes on a model that never converges (docs/ENERGYPLUS.md).

    python scripts/warmup_cap.py                      # the outpatient prototype, January, caps 50 and 25
    python scripts/warmup_cap.py --days 2 --caps 50,25,12

Runs the model's own controller once per cap (``PatchOptions.max_warmup_days``) and prints one JSON line per run
(wall time, site HVAC energy, discomfort, ventilation shortfall), then one line with the changes against the
first cap.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time


def main(argv: list[str] | None = None) -> int:
    from bsel.buildings import get_building
    from bsel.buildings.registry import pyenergyplus_data_dir
    from bsel.provenance import cpu_model
    from bsel.sim import PatchOptions, build_runner

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="RefBldgOutPatientNew2004_Chicago.idf", help="a prototype model's file")
    parser.add_argument("--weather", default="USA_IL_Chicago-OHare.Intl.AP.725300_TMY3.epw")
    parser.add_argument("--start", default="01-01")
    parser.add_argument("--days", type=int, default=31)
    parser.add_argument("--caps", default="50,25", help="comma-separated warm-up caps (days); the first is compared")
    args = parser.parse_args(argv)
    data = pyenergyplus_data_dir()
    spec = get_building(data / "model" / args.model, data / "weather" / args.weather)
    rows = []
    for cap in (int(c) for c in args.caps.split(",")):
        options = PatchOptions(start=args.start, days=args.days, max_warmup_days=cap)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            result = build_runner(spec, options, tmp).run(None)
            wall = time.perf_counter() - t0
        k = result.kpis.to_dict()
        row = {
            "cap_days": cap,
            "wall_s": round(wall, 1),
            "total_kwh": k["total_kwh"],
            "discomfort_kh": k["discomfort_kh"],
        }
        row["ventilation_short_h"] = k.get("ventilation_short_h")
        rows.append(row)
        print(json.dumps(row), flush=True)
    first = rows[0]
    summary = {
        "model": args.model,
        "days": args.days,
        "cpu": cpu_model(),
        **{
            f"cap_{r['cap_days']}": {
                "wall_ratio": round(r["wall_s"] / first["wall_s"], 3),
                "energy_rel_change": (r["total_kwh"] - first["total_kwh"]) / first["total_kwh"],
                "discomfort_rel_change": (r["discomfort_kh"] - first["discomfort_kh"]) / first["discomfort_kh"],
            }
            for r in rows[1:]
        },
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
