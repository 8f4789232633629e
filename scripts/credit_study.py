"""Make docs/results_credit.csv and print the tables of docs/CREDIT.md (the zone-credit study).

    python scripts/credit_study.py --db results/credit.duckdb --logs results/credit_logs --out docs/results_credit.csv

Resumable: the ground-truth runs are kept in the store and the logs in ``--logs``; a rerun simulates only what
is missing. The library function is :func:`bsel.experiments.credit.credit_study`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--buildings", default="B_SF,B_Denver", help="comma-separated bundled buildings")
    parser.add_argument("--objective", default="site")
    parser.add_argument("--bands", default="0,0.1,0.2", help="comma-separated exploration half-widths")
    parser.add_argument("--log-days", type=int, default=14)
    parser.add_argument("--eval-days", type=int, default=14)
    parser.add_argument("--policies", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--zones", action="append", default=[], metavar="BUILDING:ZONE,ZONE", help="only these zones of a building"
    )
    parser.add_argument("--db", type=Path, default=Path("results/credit.duckdb"))
    parser.add_argument("--logs", type=Path, default=Path("results/credit_logs"))
    parser.add_argument("--out", type=Path, default=Path("docs/results_credit.csv"))
    parser.add_argument(
        "--check-period",
        metavar="BUILDING:DAYS:ZONE,ZONE",
        help="instead of the study: how the one-zone values over --eval-days and DAYS rank alike in these zones",
    )
    args = parser.parse_args(argv)

    import torch

    from bsel.experiments.credit import credit_markdown, credit_study
    from bsel.store import ResultsStore

    torch.set_num_threads(1)
    args.db.parent.mkdir(parents=True, exist_ok=True)
    if args.check_period:
        from bsel.experiments.credit import period_agreement
        from bsel.markdown import markdown_table

        building, days, zones = args.check_period.split(":")
        agreement = period_agreement(
            building, store=ResultsStore(args.db), objective=args.objective, days=(args.eval_days, int(days)),
            n_policies=args.policies, seed=args.seed, zones=zones.split(","), workers=args.workers,
        )  # fmt: skip
        print(markdown_table(agreement, floatfmt=".3f"))
        return 0
    study = credit_study(
        args.buildings.split(","),
        store=ResultsStore(args.db),
        objective=args.objective,
        bands=[float(b) for b in args.bands.split(",")],
        log_days=args.log_days,
        eval_days=args.eval_days,
        n_policies=args.policies,
        seed=args.seed,
        workers=args.workers,
        zones={b: z.split(",") for b, z in (item.split(":", 1) for item in args.zones)} or None,
        log_dir=args.logs,
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    study.metrics.to_csv(args.out, index=False, float_format="%.6g")
    print(credit_markdown(study))
    print(json.dumps(study.setting))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
