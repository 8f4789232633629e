"""Pieces several pages show: the current selection and rankings (computed through the caches with a progress
bar), and tables built from them."""

from __future__ import annotations

import pandas as pd
import streamlit as st

from bsel.app.context import Inputs, require
from bsel.app.engine import compute_rankings, compute_selection
from bsel.app.labels import policy_labels
from bsel.app.state import SelectionOptions, get_options
from bsel.app.ui import ProgressBar
from bsel.ope import method_label
from bsel.selection.config import AUTO_METHOD

__all__ = [
    "assignment_table",
    "current_rankings",
    "current_selection",
    "policy_metadata",
    "show_assignment",
    "zone_logged_value",
]


def current_selection(inputs: Inputs, options: SelectionOptions | None = None):
    """The selection for the session's inputs and options (None, with the reason shown, if it cannot be made)."""
    if not require(inputs, "model", "logs", "library"):
        return None
    bar = ProgressBar("Selecting a policy per zone")
    try:
        return compute_selection(inputs, options or get_options(), progress=bar)
    finally:
        bar.close()


def current_rankings(inputs: Inputs, options: SelectionOptions | None = None, methods=None) -> pd.DataFrame | None:
    """Every method's ranking of the library in every zone (None, with the reason shown, if unavailable)."""
    if not require(inputs, "model", "logs", "library"):
        return None
    bar = ProgressBar("Scoring the library with each method")
    try:
        return compute_rankings(inputs, options or get_options(), methods, progress=bar)
    finally:
        bar.close()


def policy_metadata(inputs: Inputs) -> pd.DataFrame:
    """Manifest columns worth showing next to a policy id, named in words (``trained for zone``, ``variant``,
    ``diversity weight``, ``seed``)."""
    m = inputs.library.manifest
    cols = [c for c in ("policy_id", "zone", "variant", "diversity_weight", "seed") if c in m.columns]
    return m[cols].rename(columns={"zone": "trained for zone", "diversity_weight": "diversity weight"})


def zone_method_labels(selection) -> dict[str, str]:
    """Zone -> label of the step-5 method its selection used (recorded per zone; the configured one for older files)."""
    fallback = selection.config.step5_method
    return {z: method_label(s.diagnostics.get("step5_method", fallback)) for z, s in selection.zones.items()}


def step5_text(selection) -> str:
    """Step-5 method as the selection used it: its label, or for ``"auto"`` the methods it chose and in how many zones
    (``"SNIP* in 12 zones, SNIPW in 3 zones (chosen per zone from its logs: ...)"``)."""
    if selection.config.anchor is not None:
        return f"the policies acting most like the fixed fraction {selection.config.anchor:g} (anchored)"
    if selection.config.step5_method != AUTO_METHOD:
        return method_label(selection.config.step5_method)
    counts = pd.Series(zone_method_labels(selection), dtype=object).value_counts(sort=False)
    parts = [f"{label} in {n} zone{'s' if n != 1 else ''}" for label, n in counts.items()]
    return f"{', '.join(parts)} (chosen per zone from its logs: SNIPW where they explore, SNIP* otherwise)"


def assignment_table(selection, inputs: Inputs) -> pd.DataFrame:
    """One row per zone: the selected policy, its metadata, score, cluster and the estimator diagnostics."""
    table = selection.table()
    table = table.merge(policy_metadata(inputs), on="policy_id", how="left")
    opts = selection.config
    score_label = f"score ({method_label(opts.step5_method)})"
    if opts.anchor is not None:  # anchored: the score is minus the mean distance from the anchor
        table["score"] = -table["score"]
        score_label = f"mean distance of its actions from {opts.anchor:g}"
    elif opts.step5_method == AUTO_METHOD:  # step-5 method chosen per zone: name it per zone
        table.insert(table.columns.get_loc("score"), "step-5 method", table["zone"].map(zone_method_labels(selection)))
        score_label = "score (step 5)"
    table = table.rename(
        columns={
            "score": score_label,
            "n_clusters": "k",
            "rows_used": "rows used",
        }
    )
    warnings = {z: "; ".join(s.diagnostics.get("warnings") or []) for z, s in selection.zones.items()}
    evidence = {z: s.diagnostics.get("evidence", "") for z, s in selection.zones.items()}
    reasons = {z: "; ".join(s.diagnostics.get("evidence_reasons") or []) for z, s in selection.zones.items()}
    table.insert(2, "evidence", table["zone"].map(evidence))
    table["why the evidence is weak"] = table["zone"].map(reasons)
    table["notes"] = table["zone"].map(warnings)
    names = policy_labels(inputs.library.manifest)
    table.insert(1, "policy", table["policy_id"].map(lambda p: names.get(p, p)))
    front = ["zone", "policy", "policy_id", "trained for zone", "variant", "diversity weight"]
    return table[[c for c in front if c in table] + [c for c in table.columns if c not in front]]


def show_assignment(selection, inputs: Inputs) -> None:
    """The assignment table, tall enough to show every zone of a typical building without scrolling."""
    table = assignment_table(selection, inputs).drop(columns=["policy_index"], errors="ignore")
    weak = int((table["evidence"] == "weak").sum())
    if weak:
        from bsel.selection.evidence import EXPLORATION_ADVICE

        st.warning(
            f"The logs give weak evidence for the pick in {weak} of {len(table)} zones (see the table): "
            f"{EXPLORATION_ADVICE}."
        )
    st.dataframe(table, hide_index=True, width="stretch", height=min(38 + 35 * len(table), 1100))


def zone_logged_value(inputs: Inputs, zone: str, options: SelectionOptions | None = None) -> float:
    """The logged behaviour's own value in ``zone`` under the session's reward (the mean logged reward of the rows
    the OPE methods score): what a value estimator's interval is held against
    (:func:`bsel.selection.evidence.score_evidence`). NaN for a zone without such rows."""
    from bsel.app.engine import selection_config
    from bsel.logs.loader import to_arrays
    from bsel.selection.evidence import logged_value

    config = selection_config(options or get_options())
    return logged_value(to_arrays(inputs.logs, zone, include_hvac_off=config.include_hvac_off), config.reward)
