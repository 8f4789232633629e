"""Overview: what the session works on and the result on it (the default building, sample log and library on a
fresh start, so a new user sees a complete selection without uploading anything)."""

from __future__ import annotations

import pandas as pd
import streamlit as st

from bsel.app.context import load_inputs, require
from bsel.app.engine import (
    rankings_status,
    selection_status,
    start_background_defaults,
    start_background_rankings,
)
from bsel.app.frame import page_guard
from bsel.app.labels import policy_labels
from bsel.app.state import REWARD_LABELS, get_options
from bsel.app.views import current_rankings, current_selection, show_assignment, step5_text
from bsel.ope import METHOD_LABELS, method_label

#: The background work of the Overview: what it is called on the page, and its status function.
_WORK = {
    "selection": ("Selecting a policy per zone", selection_status),
    "rankings": ("Scoring the library with every method", rankings_status),
}


@st.fragment(run_every=1.0)
def _progress(work: str, inputs, options) -> None:
    """Progress of one part of the background work; the whole page is drawn again once it is done (or a zone
    failed there: the page then computes that zone itself and shows why)."""
    what, status = _WORK[work]
    ready, total, state = status(inputs, options)
    if ready >= total or state == "ended":
        st.rerun(scope="app")
    st.progress(
        ready / total if total else 0.0,
        text=f"{what} in the background: {ready} of {total} zones done. The other pages can be used meanwhile.",
    )


def _render() -> None:
    st.title("bsel: a pre-trained control policy for every VAV zone")
    st.markdown(
        "bsel picks, per VAV zone, one RL policy from a library of pre-trained policies, using two weeks of the "
        "building's BMS logs (clustering + two-step off-policy evaluation), validates the pick in EnergyPlus "
        "against the building's own controller, and exports the chosen policies. Change the inputs on the "
        "**Building** and **Logs** pages and the options on the **Selection** page; everything below updates."
    )
    inputs = load_inputs()
    options = get_options()
    c = st.columns(3)
    c[0].metric("Building", inputs.building.label)
    if inputs.model is not None:
        c[0].caption(f"{len(inputs.model.zones)} VAV zones, {inputs.model.floor_area_m2:,.0f} m2 of floor area")
    c[1].metric("Logs", f"{inputs.logs.days:.0f} days" if inputs.logs else "none")
    if inputs.logs is not None:
        c[1].caption(inputs.logs_choice.label)
    c[2].metric("Policy library", f"{len(inputs.library)} policies" if inputs.library else "not available")
    if inputs.library is not None:
        lib = inputs.library.summary()
        c[2].caption(
            f"{len(lib['variants'])} training variants, diversity weights "
            f"{', '.join(f'{w:g}' for w in lib['diversity_weights'])}"
        )

    if not require(inputs, "model", "logs", "library"):
        return
    ready, total, state = selection_status(inputs, options)
    if ready < total and state != "ended":  # heavy work: in the background, the page stays usable meanwhile
        start_background_defaults(inputs, options)
        _progress("selection", inputs, options)
        return
    selection = current_selection(inputs, options)
    if selection is None:
        return
    st.subheader("Selected policy per zone")
    if selection.config.anchor is not None:
        how = f"Anchored: each zone gets the library policy acting most like the fixed fraction {options.anchor:g}"
    else:
        step3_method, step5_method = method_label(options.step3_method), step5_text(selection)
        how = f"{step3_method} ranks the clusters, {step5_method} the best cluster's policies"
    st.caption(f"{how}; objective: {REWARD_LABELS[options.reward]}; seed {options.seed}.")
    show_assignment(selection, inputs)

    st.subheader("Best policy per zone by each method")
    ready, total, state = rankings_status(inputs, options)
    if ready < total and state != "ended":  # every method on every zone: in the background too
        start_background_rankings(inputs, options)
        _progress("rankings", inputs, options)
        return
    rankings = current_rankings(inputs, options)
    if rankings is None:
        return
    best = rankings.sort_values(["zone", "method", "rank"]).groupby(["zone", "method"], sort=True).head(1)
    # a method that gives every policy of a zone the same score cannot rank there: say so, show no "best"
    spread = rankings.groupby(["zone", "method"])["score"].agg(lambda v: v.max() - v.min())
    tied = spread[spread == 0].index
    best = best.assign(policy_id=best["policy_id"].astype(object))
    mask = best.set_index(["zone", "method"]).index.isin(tied)
    best.loc[mask, "policy_id"] = "cannot rank (all scores equal)"
    names = policy_labels(inputs.library.manifest)
    best["policy"] = best["policy_id"].map(lambda p: names.get(p, p))  # each method's best, in words
    wide = best.pivot_table(index="zone", columns="method", values="policy", aggfunc="first")
    wide = wide.rename(columns=METHOD_LABELS)
    agree = pd.DataFrame(
        {
            "selected policy": {z: names.get(s.policy_id, s.policy_id) for z, s in selection.zones.items()},
            "selected": {z: s.policy_id for z, s in selection.zones.items()},
        }
    )
    st.dataframe(wide.join(agree), width="stretch")
    st.caption(
        "Each method's best policy in words; the selected policy also by its id, which reads variant_wW_sS/i: the "
        "trained variant, its diversity weight W, seed S and the zone i of the source building it was trained for."
    )
    c1, c2, c3 = st.columns(3)
    c1.page_link("pages/rankings.py", label="Rankings and agreement", icon=":material/leaderboard:")
    c2.page_link("pages/clusters.py", label="Clusters", icon=":material/bubble_chart:")
    c3.page_link("pages/validation.py", label="Validate in EnergyPlus", icon=":material/science:")


with page_guard("Overview"):
    _render()
