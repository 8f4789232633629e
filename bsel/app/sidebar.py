"""The sidebar every page shares: what the session works on (building, logs, library, store)."""

from __future__ import annotations

import streamlit as st

from bsel.app.loaders import folders_fingerprint, load_library
from bsel.app.state import (
    OBJECTIVE_NAMES,
    REWARD_LABELS,
    get_building_choice,
    get_logs_choice,
    get_options,
    get_settings,
    library_folders,
)
from bsel.app.ui import error_message
from bsel.ope import method_label

__all__ = ["render_sidebar"]


def render_sidebar() -> None:
    settings = get_settings()
    building = get_building_choice()
    logs = get_logs_choice()
    options = get_options()
    with st.sidebar:
        st.markdown("### Session")
        st.markdown(f"**Building** `{building.label}`")
        st.markdown(f"**Logs** {logs.label}")
        folders = library_folders(settings, options)
        if folders_fingerprint(folders) is None:
            st.markdown("**Library** none yet")
        else:
            try:
                lib = load_library(folders)
                trained = ", ".join(OBJECTIVE_NAMES.get(o, o) for o in lib.objectives)
                which = f"set {lib.name}" if lib.sets else f"folder {lib.name}"
                st.markdown(f"**Library** {which}: {len(lib)} policies, trained for: {trained}")
            except Exception as exc:  # noqa: BLE001 - the page shows the full error when it needs the library
                st.markdown(f"**Library** unreadable: {error_message(exc)}")
        where = f"the Ray cluster at `{settings.ray_address}`" if settings.ray_address else "this machine"
        st.markdown(f"**Simulations** run on {where}")
        st.markdown(
            f"**Selection** {method_label(options.step3_method)} then "
            f"{method_label(options.step5_method)}, objective "
            f"{REWARD_LABELS.get(options.reward, options.reward)}, seed {options.seed}"
        )
