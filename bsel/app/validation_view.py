"""What the Validation page shows of a validation: the guard's hand-backs apart from its notes, which stored run
is the assignment that ships, the per-zone and time-series frames with the shipped assignment beside the raw pick
and the default, the run history with every simulation counted and named (pure functions of report dicts and
store frames; no Streamlit here)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import pandas as pd

from bsel.app.labels import assignment_label, policy_label
from bsel.workflows.validate import SHIPPED_CONTROLLER

__all__ = [
    "SHIPPED",
    "TRUSTWORTHY_DAYS",
    "guard_tables",
    "history_table",
    "label_runs",
    "period_advice",
    "report_runs",
    "saving_text",
    "shipped_assignment",
    "shipped_counts",
]

#: The controller name of the assignment that ships (the guarded one; the refined or selected one without guard):
#: the name of its stored run too.
SHIPPED = SHIPPED_CONTROLLER
#: Fewer simulated days than this are too few to trust a verdict: a month covers the weekly cycle four times and
#: the weather of more than one spell.
TRUSTWORTHY_DAYS = 28


def guard_tables(
    guarded: Mapping[str, Any], names: Mapping[str, str] | None = None
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The guard's decision as two tables: ``(handed_back, notes)``.

    ``handed_back``: one row per zone the guard handed back to the building's own controller: ``zone``, ``why it
    goes back`` and ``note`` (the guard's remark on it, if any). ``notes``: one row per zone that keeps its
    assignment but carries a remark (e.g. its own minimum fraction lies below the library's range): ``zone``,
    ``keeps`` (what it runs, in plain words, with ``names``: policy id -> its label), ``policy id`` and ``note``.
    ``guarded``: the report's ``guarded`` block."""
    reverted = dict(guarded.get("reverted") or {})
    notes = dict(guarded.get("notes") or {})
    assignment = dict(guarded.get("assignment") or {})
    back = pd.DataFrame(
        [{"zone": z, "why it goes back": why, "note": notes.get(z, "")} for z, why in reverted.items()],
        columns=["zone", "why it goes back", "note"],
    )
    kept = pd.DataFrame(
        [
            {
                "zone": z,
                "keeps": (names or {}).get(assignment.get(z)) or policy_label(assignment.get(z)),
                "policy id": assignment.get(z) or "",
                "note": note,
            }
            for z, note in notes.items()
            if z not in reverted
        ],
        columns=["zone", "keeps", "policy id", "note"],
    )
    return back, kept


def shipped_assignment(report: Mapping[str, Any]) -> dict[str, str | None]:
    """The assignment that ships, as the export reads the report (:func:`bsel.selection.export.export_plan`): the
    guard's when the guard ran, else the selected one (a refinement without the guard is not shipped)."""
    guarded = report.get("guarded")
    if guarded and guarded.get("assignment") is not None:
        return dict(guarded["assignment"])
    return dict(report.get("assignment") or {})


def shipped_counts(report: Mapping[str, Any]) -> dict[str, int]:
    """What the guarded assignment does with the zones of the pick, counted as Export counts them: ``kept`` (a
    policy or a constant fraction: a model in the zip), ``handed_back`` (by the guard: the report's ``reverted``)
    and ``refined_to_default`` (set to the building's own controller by the refinement, not by the guard), out of
    ``picked`` (the zones of the pick). ``report``: a ``bsel-validation/1`` object with a ``guarded`` block."""
    guarded = report.get("guarded") or {}
    assignment = dict(guarded.get("assignment") or {})
    reverted = set(guarded.get("reverted") or {})
    picked = [z for z, p in (report.get("assignment") or {}).items() if p is not None]
    kept = [z for z, p in assignment.items() if p is not None]
    to_default = [z for z in picked if assignment.get(z) is None and z not in reverted]
    return {
        "picked": len(picked),
        "kept": len(kept),
        "handed_back": len(reverted),
        "refined_to_default": len(to_default),
    }


def _key(assignment: Mapping[str, Any] | None) -> frozenset:
    """An assignment without the zones at the building's own controller (they are the same run either way)."""
    return frozenset((z, p) for z, p in (assignment or {}).items() if p is not None)


def label_runs(runs: pd.DataFrame, report: Mapping[str, Any] | None) -> dict[str, list[str]]:
    """Run id -> the controller names a done stored run of one validation stands for on the charts: ``default``,
    ``selected`` (the raw pick; every month of a rotation) and :data:`SHIPPED` for the run of the assignment that
    ships: the run stored for it (controller :data:`SHIPPED`, with its time series), else, with the validation's
    ``report`` (when the guard ran), the run whose assignment is the guarded one (the default or selected run
    itself, or one of the refinement's runs). A run may carry two names (the guard kept the pick as it was)."""
    ship = _key(shipped_assignment(report)) if report and report.get("guarded") else None
    done = runs[runs["status"] == "done"] if len(runs) else runs
    shipped_found = bool(len(done)) and bool((done["controller"] == SHIPPED).any())
    out: dict[str, list[str]] = {}
    stored_shipped = False
    for r in done.itertuples():
        names = []
        if r.controller == "default":
            names.append("default")
        elif r.controller in ("selected", "rotation"):
            names.append("selected")
        elif r.controller == SHIPPED and not stored_shipped:
            names.append(SHIPPED)
            stored_shipped = True
        config = json.loads(r.config_json or "{}")
        assignment = {} if r.controller == "default" else config.get("assignment")
        if ship is not None and not shipped_found and assignment is not None and _key(assignment) == ship:
            names.append(SHIPPED)
            shipped_found = True
        if names:
            out[r.run_id] = names
    return out


def saving_text(value: Any, base: Any, what: str = "energy") -> str:
    """A change against the default in words, never a signed figure: ``"saves 5.2 % of energy"``, ``"uses 3.0 %
    more energy"``, ``"the same energy"``, or ``"n/a"`` without a reference."""
    try:
        v, b = float(value), float(base)
    except (TypeError, ValueError):
        return "n/a"
    if not (b == b and v == v) or b == 0:
        return "n/a"
    pct = 100 * (v - b) / abs(b)
    if abs(pct) < 0.05:
        return f"the same {what}"
    return f"saves {-pct:.1f} % of {what}" if pct < 0 else f"uses {pct:.1f} % more {what}"


def report_runs(report: Mapping[str, Any]) -> dict[str, int]:
    """Simulations of a validation that the results store does not hold, from its report: ``guard`` (the guard's
    hand-back runs) and ``reference`` (the fixed-fraction reference: its default and one run per fraction)."""
    guarded = report.get("guarded") or {}
    baseline = report.get("baseline") or {}
    reference = (len(baseline.get("fixed") or []) + 1) if baseline else 0
    return {"guard": int(guarded.get("runs") or 0), "reference": reference}


def history_table(groups: pd.DataFrame, reports: Mapping[str, Mapping[str, Any]]) -> pd.DataFrame:
    """The run history as the page shows it: one row per validation, named by building, period and the assignment
    that ships, with every simulation counted: the default and selected runs (or the months of a rotation), the
    refinement's, the guard's and the reference's (the last two known from the validation's report only; "not
    known" without it). ``groups``: :func:`bsel.app.loaders.validation_groups`; ``reports``: group id -> its
    ``bsel-validation/1`` report."""
    rows = []
    for g in groups.itertuples():
        report = reports.get(g.group_id)
        shipped_runs = int(getattr(g, "n_shipped", 0) or 0)
        stored = int(g.n_runs) + int(getattr(g, "n_refinement", 0) or 0) + shipped_runs
        extra = report_runs(report) if report else None
        days = int(g.days) if g.days == g.days and g.days is not None else None
        period = f"{g.start} + {days} d" if days is not None else str(g.start)
        if report:
            what = "ships " + assignment_label(shipped_assignment(report))
        else:
            what = "policy rotation" if g.rotate else "selected assignment"
        rows.append(
            {
                "validation": f"{g.building}, {period}: {what}" + (f" ({g.label})" if g.label else ""),
                "started": pd.to_datetime(g.created_at).strftime("%Y-%m-%d %H:%M UTC"),
                "status": g.status,
                "simulations": str(stored + sum(extra.values()))
                if extra is not None
                else f"{stored} stored (guard and reference: no report)",
                "default and selected": int(g.n_runs),
                "refinement": int(getattr(g, "n_refinement", 0) or 0),
                "run of what ships": shipped_runs,
                "guard": str(extra["guard"]) if extra is not None else "not known (no report)",
                "reference": str(extra["reference"]) if extra is not None else "not known (no report)",
                "policy rotation": "yes" if g.rotate else "no",
                "id": g.group_id,
            }
        )
    return pd.DataFrame(rows)


def period_advice(days: int | None, logs_days: float | None = None, logs_start: str | None = None) -> str | None:
    """What would make a validation over ``days`` trustworthy, or ``None`` when it covers a month or more."""
    if days is None or days >= TRUSTWORTHY_DAYS:
        return None
    if logs_days is not None and logs_start:
        logs = f", or at least the {logs_days:.0f} days the logs cover (from {logs_start})" if logs_days > days else ""
    else:
        logs = ", or at least the period the logs cover"
    return (
        f"{days} simulated day(s) are too few to trust the verdict: a short period holds few weather spells and "
        "few of each weekday, so a saving there may not hold over the season. Validate over a month "
        f"({TRUSTWORTHY_DAYS} days or more){logs} before shipping the result."
    )
