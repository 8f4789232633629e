"""Part 1 of the results document: the headroom of each target building, and how much of it a pick takes.

Per building and month: the building's own controller, the best fixed minimum fraction (the same fraction in every
zone, the best of 0.1 ... 1.0 that saves energy with discomfort within 5 % of the default's), Best GT (per zone the
library policy with the best ground-truth value of the objective, all policies of the run simulated in every zone),
the GK -> SNIP* pick from two weeks of the building's own logs, and that pick after the guard (zones whose policy
does not help are handed back to the building's controller). All judged by the objective ``site``: every HVAC end
use in every carrier, plant included, plus the comfort weight times the discomfort.
"""

from __future__ import annotations

import pandas as pd

from bsel.energy import CARRIER_GROUPS, GROUP_KPI
from bsel.experiments.ground_truth import best_assignment
from bsel.experiments.study import StudyContext, month_period
from bsel.markdown import markdown_table, percent
from bsel.objective import get_objective
from bsel.selection import Assignment
from bsel.validation.baseline import DEFAULT_FRACTIONS, baseline_report
from bsel.validation.verdict import kpi_change, verdict

__all__ = [
    "HEADROOM_CONTROLLERS",
    "carrier_columns",
    "headroom_markdown",
    "headroom_part",
    "headroom_rows",
    "judgement",
]

#: The rows of each (building, month), in order.
HEADROOM_CONTROLLERS = ("Default", "Best fixed fraction", "Best GT", "GK-SNIP*", "GK-SNIP* guarded")

#: Short column names of the carrier groups that differ from their display labels.
_SHORT = {"electricity": "HVAC electricity", "natural_gas": "gas"}
#: KPI -> column of the tables (MWh), in :data:`~bsel.energy.GROUP_KPI`'s order; a carrier no building of the run
#: uses is left out (:func:`carrier_columns`).
_CARRIERS = {
    kpi: f"{_SHORT.get(group, CARRIER_GROUPS[group].split(' (')[0].lower())} (MWh)" for group, kpi in GROUP_KPI.items()
}


def judgement(default: dict, values: dict, objective, *, is_default: bool = False) -> dict:
    """How a run compares with the building's own controller: ``objective_cost`` (kWh-equivalent, lower is
    better), ``change_total_kwh``, ``change_discomfort_kh`` (relative) and ``improvement`` (the verdict by
    ``objective``; ``None`` for the default's own row)."""
    rel, _ = kpi_change(default, values)
    return {
        "objective_cost": -objective.value(values),
        "change_total_kwh": rel["total_kwh"],
        "change_discomfort_kh": rel["discomfort_kh"],
        "improvement": None if is_default else bool(verdict(default, values, objective=objective)["improvement"]),
    }


def carrier_columns(rows: pd.DataFrame) -> dict[str, str]:
    """The carriers (KPI -> column) that are non-zero in some row of ``rows``."""
    return {k: v for k, v in _CARRIERS.items() if k in rows and rows[k].fillna(0).abs().gt(0).any()}


def headroom_rows(ctx: StudyContext, building: str, month: int, objective: str = "site") -> pd.DataFrame:
    """The rows of one building and month (see the module docstring): ``building, month, period, controller,
    detail`` and the KPIs, ``objective_cost`` (kWh-equivalent, lower is better), ``change_total_kwh``,
    ``change_discomfort_kh`` and ``improvement`` against the default."""
    budget = ctx.budget
    start, days = month_period(month, budget.eval_start, budget.eval_days)
    log_key = (building, *month_period(month, budget.log_start, budget.log_days), 0.0)
    spec = ctx.spec(building)
    obj = get_objective(objective)
    truth = ctx.truth(building, start, days, objective)
    best_gt = Assignment(best_assignment(truth))
    pick = ctx.selections([(log_key, objective, "gk", "snip")])[(log_key, objective, "gk", "snip")]
    picked = Assignment(pick.assignment())
    candidates: dict[str, Assignment | float] = {"Default": Assignment(), "Best GT": best_gt, "GK-SNIP*": picked}
    candidates.update({f"{f:.2f}": f for f in DEFAULT_FRACTIONS})
    kpis = ctx.runs.kpis(spec, start, days, candidates)
    base = baseline_report(
        spec.key, start, days, obj, kpis["Default"], {f: kpis[f"{f:.2f}"] for f in DEFAULT_FRACTIONS}
    )
    decision = ctx.runs.guard(
        spec, start, days, picked, objective, default_kpis=kpis["Default"], selected_kpis=kpis["GK-SNIP*"]
    )
    kept = sum(p is not None for p in decision["assignment"].values())
    shown = {
        "Default": (kpis["Default"], "the building's own controller"),
        "Best fixed fraction": (
            (kpis[f"{base.best:.2f}"], f"{base.best:g} in every zone")
            if base.best is not None
            else (kpis["Default"], "none beats the default: the default's row")
        ),
        "Best GT": (kpis["Best GT"], f"{truth['policy_id'].nunique()} policies, {truth['zone'].nunique()} zones"),
        "GK-SNIP*": (kpis["GK-SNIP*"], f"from logs {log_key[1]} + {log_key[2]} d"),
        "GK-SNIP* guarded": (decision["kpis"], f"{decision['choice']}: {kept} of {len(decision['assignment'])} zones"),
    }
    rows = []
    for controller in HEADROOM_CONTROLLERS:
        values, detail = shown[controller]
        rows.append(
            {
                "building": building,
                "month": int(month),
                "period": f"{start} + {days} d",
                "controller": controller,
                "detail": detail,
                **{k: values.get(k) for k in ("total_kwh", "discomfort_kh", *_CARRIERS)},
                **judgement(kpis["Default"], values, obj, is_default=controller == "Default"),
            }
        )
    return pd.DataFrame(rows)


def headroom_part(ctx: StudyContext) -> pd.DataFrame:
    """:func:`headroom_rows` of every building and month of the budget, one frame."""
    budget = ctx.budget
    frames = [headroom_rows(ctx, b, m) for b in budget.headroom_buildings for m in budget.headroom_months]
    return pd.concat(frames, ignore_index=True)


def headroom_markdown(budget, rows: pd.DataFrame) -> str:
    """Section 1 of THESIS_RESULTS.md."""
    carriers = carrier_columns(rows)
    table = pd.DataFrame(
        {
            "building": rows["building"],
            "period": rows["period"],
            "controller": rows["controller"],
            "what": rows["detail"],
            **{col: rows[k] / 1000 for k, col in carriers.items()},
            "total (MWh)": rows["total_kwh"] / 1000,
            "vs default": rows["change_total_kwh"].map(percent),
            "discomfort (K*h per zone)": rows["discomfort_kh"],
            "objective (MWh-eq.)": rows["objective_cost"] / 1000,
            "saves, comfort kept": rows["improvement"].map(lambda v: "" if v is None else ("yes" if v else "no")),
        }
    )
    lines = []
    for (b, period), g in rows.groupby(["building", "period"], sort=False):
        get = g.set_index("controller")
        fixed, guarded = get.loc["Best fixed fraction"], get.loc["GK-SNIP* guarded"]
        room = fixed["change_total_kwh"] if fixed["improvement"] else 0.0
        lines.append(
            f"- {b}, {period}: HVAC energy {percent(room) or '+0.0 %'} with the best fixed fraction "
            f"({fixed['detail']}), {percent(guarded['change_total_kwh'])} with the guarded pick "
            f"({'a saving with comfort kept' if guarded['improvement'] else 'no saving with comfort kept'})."
        )
    guarded = rows[rows["controller"] == "GK-SNIP* guarded"]
    fixed = rows[rows["controller"] == "Best fixed fraction"]
    worse = guarded[guarded["objective_cost"] > rows.loc[rows["controller"] == "Default", "objective_cost"].to_numpy()]
    behind = int((guarded["objective_cost"].to_numpy() > fixed["objective_cost"].to_numpy()).sum())
    lines.append(
        f"- Over the {len(guarded)} building-months the guarded pick saves with comfort kept in "
        f"{int(guarded['improvement'].sum())}, costs more than the building's own controller (objective `site`) "
        f"in {len(worse)}, and costs more than the best fixed fraction in {behind}."
    )
    return "\n".join(
        [
            "## 1. Headroom: what each building leaves on the table, and how much of it a pick takes",
            "",
            "Per target building and month: the building's own controller; the best fixed minimum fraction (one "
            "value in every zone, the best of 0.1 ... 1.0 that saves site energy with discomfort within 5 % of the "
            "default's); Best GT (per zone the policy with the best ground-truth value, from every policy of the "
            f"run simulated in every zone at once, {budget.gt_protocol} protocol); the GK -> SNIP* pick from "
            f"{budget.log_days} days of the building's own logs at the start of the month; that pick after the "
            "guard. Objective `site`: every HVAC end use in every carrier, plant included, plus 20 kWh per K*h of "
            "discomfort (docs/OBJECTIVE.md). Best GT combines per-zone bests measured with every zone under the "
            "same policy, so its combination can do worse than its parts.",
            "",
            markdown_table(table, floatfmt=".3f"),
            "",
            *lines,
            "",
            "Per row: `results_headroom.csv`.",
        ]
    )
