"""Selection: the options of the two-step selection and the per-zone assignment it gives."""

from __future__ import annotations

import json
import math

import pandas as pd
import streamlit as st

from bsel.app.context import load_inputs
from bsel.app.engine import methods, step5_choices
from bsel.app.frame import page_guard
from bsel.app.labels import policy_labels
from bsel.app.state import REWARD_LABELS, SelectionOptions, get_options, get_settings, set_options
from bsel.app.ui import show_error
from bsel.app.uploads import safe_name
from bsel.app.views import current_selection, show_assignment, step5_text
from bsel.ope import method_label
from bsel.policies.sets import ALL_SETS, LIBRARY_SETS
from bsel.spaces import ACTION_LOW

_SAVED = "bsel_saved_selection"


#: How the Library set choice reads.
SET_LABELS = {
    "": "the objective's set",
    "heating": "heating (thesis reward)",
    "site": "site (whole building)",
    ALL_SETS: "all sets",
}


def _options_form(current: SelectionOptions) -> None:
    ms = list(methods())
    with st.form("selection_options"):
        st.markdown(
            "**Two-step selection**: the library's policies are clustered, the clusters ranked by the step-3 method "
            "and the members of the best cluster by the step-5 method; with *Act like a fixed fraction*, every zone "
            "gets the policy acting most like that fraction instead."
        )
        c = st.columns(3)
        a = c[0].selectbox(
            "Step-3 method (rank the clusters)",
            ms,
            index=ms.index(current.step3_method) if current.step3_method in ms else 0,
            format_func=method_label,
        )
        bs = list(step5_choices())
        b = c[1].selectbox(
            "Step-5 method (rank the best cluster)",
            bs,
            index=bs.index(current.step5_method) if current.step5_method in bs else 0,
            format_func=method_label,
            help="auto: per zone, SNIPW when its logs explore the minimum fraction (a band of +-0.075 or more), "
            "else SNIP*; the ranking study of the results document found each the better pick there.",
        )
        rewards = list(REWARD_LABELS)
        reward = c[2].radio(
            "Objective", rewards, index=rewards.index(current.reward), format_func=REWARD_LABELS.get, horizontal=False
        )
        c = st.columns(4)
        top_k = c[0].number_input("Top-k kept per zone", 1, 50, int(current.top_k))
        seed = c[1].number_input("Seed", 0, 2**31 - 1, int(current.seed))
        k_clusters = c[2].number_input("Clusters k (0: elbow)", 0, 30, int(current.k_clusters))
        n_reps = c[3].number_input("Representatives per cluster", 1, 50, int(current.n_representatives))
        c = st.columns(4)
        n_states = c[0].number_input("Feature states m", 2, 100, int(current.n_states))
        set_choices = ["", *LIBRARY_SETS, ALL_SETS]
        library_set = c[2].selectbox(
            "Library set",
            set_choices,
            index=set_choices.index(current.library_set) if current.library_set in set_choices else 0,
            format_func=lambda x: SET_LABELS.get(x, x),
            help="Which set of the library is searched: by default the set trained for the chosen objective; "
            "'all' searches both (ids prefixed by the set). Ignored when BSEL_LIBRARY_DIR names a folder.",
        )
        anchor = c[3].number_input(
            "Act like a fixed fraction (0: off)",
            0.0,
            1.0,
            float(current.anchor),
            step=0.05,
            help="Pick in every zone the library policy whose actions on the logged steps lie nearest this fixed "
            "minimum fraction, instead of the methods of steps 3 and 5. Give the best fixed fraction of the "
            "Validation page's baseline: the logs of a building's own setting cannot tell which other behaviour "
            "saves, its simulation can. Validation with the guard then judges the pick.",
        )
        rotate = c[1].toggle(
            "Policy rotation in validation",
            value=current.rotate,
            help="Re-select the policies each month from the simulated logs of the previous month (Validation page).",
        )
        if st.form_submit_button("Run selection", type="primary"):
            if 0 < anchor < ACTION_LOW:
                st.error(f"Act like a fixed fraction: give 0 (off) or {ACTION_LOW:g} to 1, not {anchor:g}")
                return
            set_options(
                SelectionOptions(
                    step3_method=a,
                    step5_method=b,
                    reward=reward,
                    rotate=bool(rotate),
                    top_k=int(top_k),
                    seed=int(seed),
                    k_clusters=int(k_clusters),
                    n_representatives=int(n_reps),
                    n_states=int(n_states),
                    library_set=str(library_set),
                    anchor=float(anchor),
                )
            )
            st.session_state.pop(_SAVED, None)
            st.rerun()


def _top_k_table(top_k, method: str, names: dict[str, str]) -> pd.DataFrame:
    """A zone's top-k in plain words: rank, policy (its plain label, then its id), score and the estimator's
    diagnostics ("not computed" where the method has none)."""

    def num(v: float, fmt: str, unit: str = "") -> str:
        return format(v, fmt) + unit if v is not None and math.isfinite(v) else "not computed"

    return pd.DataFrame(
        [
            {
                "rank": r.rank,
                "policy": names.get(r.policy_id, r.policy_id),
                "policy id": r.policy_id,
                f"score ({method})": num(r.score, ".5g"),
                "effective sample size": num(r.ess, ",.1f"),
                "coverage": num(100 * r.coverage, ".0f", " %") if math.isfinite(r.coverage) else "not computed",
                "interval of the score": (
                    f"{r.ci_low:.4g} .. {r.ci_high:.4g}"
                    if math.isfinite(r.ci_low) and math.isfinite(r.ci_high)
                    else "none (this method gives no interval)"
                ),
                "rows used": num(r.rows_used, ",.0f"),
            }
            for r in top_k
        ]
    )


def _render() -> None:
    st.title("Selection")
    options = get_options()
    _options_form(options)
    inputs = load_inputs()
    try:
        selection = current_selection(inputs, options)
    except Exception as exc:  # noqa: BLE001 - e.g. invalid options for the installed estimators
        show_error(exc, "The selection could not be made")
        return
    if selection is None:
        return
    label_step3 = method_label(options.step3_method)
    st.subheader(f"Assignment: {len(selection.zones)} zones")
    how = f"clusters by {label_step3}, then" if selection.config.anchor is not None else f"{label_step3} then"
    st.caption(
        f"{how} {step5_text(selection)}, objective: {REWARD_LABELS[options.reward]}, "
        f"library {inputs.library.name} ({len(inputs.library)} policies), seed {options.seed}, "
        f"{len(inputs.library)} policies, logs {inputs.logs_choice.label}."
    )
    show_assignment(selection, inputs)

    zone = st.selectbox("Top-k of a zone", list(selection.zones), key="selection_zone")
    zs = selection.zones[zone]
    label_step5 = method_label(zs.diagnostics.get("step5_method", options.step5_method))
    names = policy_labels(inputs.library.manifest)
    st.dataframe(_top_k_table(zs.top_k, label_step5, names), hide_index=True, width="stretch")
    for note in zs.diagnostics.get("warnings") or []:
        st.warning(f"{zone}: {note}")

    c1, c2 = st.columns(2)
    text = selection.to_json()
    c1.download_button(
        "Download selection JSON",
        text,
        file_name=safe_name(f"selection_{inputs.building.label}.json"),
        mime="application/json",
    )
    if c2.button("Save to the results store"):
        try:
            from bsel.store import ResultsStore

            sid = ResultsStore(get_settings().store_path, lock_timeout=10).save_selection(
                inputs.building.ident, selection.config.to_dict(), json.loads(text)
            )
            st.session_state[_SAVED] = sid
        except Exception as exc:  # noqa: BLE001
            show_error(exc, "The selection could not be saved")
    if _SAVED in st.session_state:
        st.success(f"Saved as selection {st.session_state[_SAVED]}.")
    st.page_link("pages/validation.py", label="Validate it in EnergyPlus", icon=":material/science:")
    st.page_link("pages/export.py", label="Export the policies", icon=":material/download:")


with page_guard("Selection"):
    _render()
