"""What the Export page shows: the zip's contents zone by zone, from the same plan the export follows
(:func:`bsel.selection.export.export_plan`), so the table and the zip cannot disagree (pure functions; no
Streamlit here)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

from bsel.app.labels import policy_label

__all__ = ["HANDED_BACK", "export_table", "matching_validation"]

#: What the table says of a zone the zip leaves to the building's own controller.
HANDED_BACK = "nothing: goes back to the building's own controller"


def matching_validation(report: Mapping[str, Any] | None, picks: Mapping[str, str]) -> dict | None:
    """``report`` (a ``bsel-validation/1`` object) when it validated these picks (zone -> policy id), else None."""
    if not report:
        return None
    assignment = report.get("assignment") or {}
    same = all(assignment.get(z) == p for z, p in picks.items() if assignment.get(z) is not None)
    return dict(report) if same and any(assignment.values()) else None


def _floor_text(row: Mapping[str, Any], validated: bool) -> str:
    if not row["exported"]:
        return ""
    if row["floor"] is not None:
        return f"{float(row['floor']):.2f}"
    if validated:
        return "scheduled: the building's own minimum of each step"
    return "none in the model (not validated)"


def export_table(
    plan: Sequence[Mapping[str, Any]], meta: Mapping[str, Mapping[str, Any]], validated: bool
) -> pd.DataFrame:
    """One row per zone of the plan: ``zone``, ``in the zip`` (a policy, a constant fraction or
    :data:`HANDED_BACK`), ``policy`` (plain words, :func:`bsel.app.labels.policy_label`), ``policy id`` (the id in
    the manifest, empty for a handed-back zone), ``constant fraction``, ``ventilation floor`` (fraction of the
    maximum flow the model never goes below), ``selected policy`` (the raw pick in plain words) and ``selected
    policy id``. ``meta``: policy id -> its library manifest row."""
    rows = []
    for row in plan:
        pid = row["policy_id"]
        if not row["exported"]:
            holds = HANDED_BACK
        elif row["fixed_fraction"] is not None:
            holds = "constant fraction (refined in the model)"
        else:
            holds = "policy" if pid == row["selected_policy_id"] else "policy (refined in the model)"
        rows.append(
            {
                "zone": row["zone"],
                "in the zip": holds,
                "policy": policy_label(pid, meta.get(pid)) if row["exported"] else "",
                "policy id": pid or "",
                "constant fraction": "" if row["fixed_fraction"] is None else f"{row['fixed_fraction']:.2f}",
                "ventilation floor": _floor_text(row, validated),
                "selected policy": policy_label(row["selected_policy_id"], meta.get(row["selected_policy_id"])),
                "selected policy id": row["selected_policy_id"],
            }
        )
    return pd.DataFrame(rows)
