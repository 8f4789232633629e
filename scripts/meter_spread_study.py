"""Print the table of docs/IMPORT.md on coarse gas meters: each spread rule's error against the simulated gas.

    python scripts/meter_spread_study.py --buildings B_SF,C --start 01-10 --days 2

Simulates each building's own controller over the period (real EnergyPlus runs); the library function is
:func:`bsel.experiments.meter_spread.meter_spread_study`.
"""

from __future__ import annotations

import argparse
import json


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--buildings", default="B_SF,C", help="comma-separated bundled buildings")
    parser.add_argument("--start", default="01-10")
    parser.add_argument("--days", type=int, default=2)
    parser.add_argument("--hours", default="1,24", help="comma-separated reading intervals of the gas meter")
    args = parser.parse_args(argv)
    from bsel.experiments.meter_spread import meter_spread_study, spread_markdown

    hours = [float(h) for h in args.hours.split(",")]
    table = meter_spread_study(args.buildings.split(","), args.start, args.days, hours)
    print(spread_markdown(table, args.start, args.days))
    print(json.dumps(table.to_dict("records")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
