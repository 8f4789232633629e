"""Print the headroom table of docs/RESULTS.md from the validation and per-zone reference files it names.

    python scripts/results_table.py docs/refinement
    python scripts/results_table.py docs/refinement --credit docs/results_credit.csv

For every ``<building>_<month>_validation.json`` (written by ``bsel validate --baseline --out``) in the folder,
and the ``<building>_<month>_per_zone.json`` next to it (the last line of ``bsel baseline --per-zone``), one row:
the building's own controller, the best uniform fraction, the per-zone reference, the raw pick, the default
flow's refined and guarded result, the runs and wall time of each, and how many zones of the shipped assignment
hold a library policy (the rest hold a constant or the building's own controller). Energy is the objective's
energy (site HVAC energy, kWh); a change is against the building's own controller. With ``--credit`` (the zone
credit study's per-zone CSV, ``scripts/credit_study.py``) it also prints, per credit and exploration band, the
mean Spearman and Regret@1 over zones, methods and buildings against the building's value.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

MONTHS = {"jan": "January", "jul": "July"}
NAME = re.compile(r"^(?P<building>.+)_(?P<month>jan|jul)(?P<variant>_explore)?_validation\.json$")


def _change(kpis: dict, base: float) -> str:
    return f"{100 * (kpis['objective_energy'] - base) / base:+.1f} %"


def _cell(kpis: dict, base: float, extra: str = "") -> str:
    short = kpis.get("ventilation_short_h")
    air = f", {short:.0f} h short" if short is not None else ""
    return f"{kpis['objective_energy']:,.0f} ({_change(kpis, base)}), {kpis['discomfort_kh']:.2f} K*h{air}{extra}"


def row(validation: dict, per_zone: dict | None, label: str) -> str:
    """One markdown row of the table."""
    default = validation["default"]
    base = float(default["objective_energy"])
    best = (validation.get("baseline") or {}).get("best")
    uniform = "not run" if not validation.get("baseline") else "none beats the default"
    if best:
        uniform = f"{best['fraction']:g}: " + _cell(best, base)
    reference = "not run"
    if per_zone is not None:
        done = "converged" if per_zone.get("converged") else "budget spent"
        reference = _cell(per_zone["kpis"], base, f"; {per_zone['runs']} runs, {per_zone['wall_s']:.0f} s, {done}")
    refined = validation.get("refined") or {}
    guarded = validation.get("guarded") or {}
    shipped = guarded.get("assignment") or refined.get("assignment") or {}
    policies = sum(1 for p in shipped.values() if p is not None and not str(p).startswith("fixed:"))
    constants = sum(1 for p in shipped.values() if p is not None and str(p).startswith("fixed:"))
    flow = "not refined"
    if refined:
        flow = _cell(guarded.get("kpis") or refined["kpis"], base)
        flow += f"; {refined['runs']} + {guarded.get('runs', 0)} guard runs, {validation['wall_s']:.0f} s"
    return (
        f"| {label} | {default['objective_energy']:,.0f}, {default['discomfort_kh']:.2f} K*h, "
        f"{default.get('ventilation_short_h', float('nan')):.0f} h short | {uniform} | {reference} | "
        f"{_change(validation['selected'], base)} | {flow} | {policies} policies, {constants} constants, "
        f"{len(shipped) - policies - constants} default |"
    )


def credit_table(path: Path) -> None:
    """Mean Spearman and Regret@1 per credit (rows) and exploration band (columns), against the building's value."""
    import pandas as pd

    data = pd.read_csv(path)
    data = data[data["truth"] == "building"]
    means = data.groupby(["credit", "band"])[["spearman", "regret@1"]].mean()
    bands = sorted(data["band"].unique())
    print("| credit | " + " | ".join(f"Spearman, band {b:g} | Regret@1, band {b:g}" for b in bands) + " |")
    print("|---|" + "---|---|" * len(bands))
    for credit in data["credit"].unique():
        cells = [f"{means.loc[(credit, b), 'spearman']:.2f} | {means.loc[(credit, b), 'regret@1']:.2f}" for b in bands]
        print(f"| {credit} | " + " | ".join(cells) + " |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--credit", type=Path, default=None, help="the credit study's CSV")
    args = parser.parse_args(argv)
    print(
        "| building, month | default controller | best uniform fraction | per-zone constants (`--per-zone`) | "
        "bsel pick (raw) | bsel default flow: refined + guarded | shipped assignment |"
    )
    print("|---|---|---|---|---|---|---|")
    found = sorted(
        (m.group("building"), m.group("month") != "jan", bool(m.group("variant")), path)
        for path in args.folder.glob("*_validation.json")
        if (m := NAME.match(path.name))
    )
    for building, _july, explore, path in found:
        month = "jul" if _july else "jan"
        validation = json.loads(path.read_text())
        ref = args.folder / f"{building}_{month}_per_zone.json"
        per_zone = json.loads(ref.read_text()) if ref.exists() else None
        label = f"{building}, {MONTHS[month]}" + (", exploration logs" if explore else "")
        print(row(validation, per_zone, label))
    if args.credit is not None:
        print()
        credit_table(args.credit)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
