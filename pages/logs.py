"""Logs: upload one or more BMS log CSVs (or keep the bundled sample), see what they contain, plot a zone."""

from __future__ import annotations

import math

import pandas as pd
import streamlit as st

from bsel.app.charts import log_zone_figure
from bsel.app.context import load_inputs, require
from bsel.app.frame import page_guard
from bsel.app.state import (
    LogsChoice,
    get_building_choice,
    get_settings,
    sample_logs_for,
    session_dir,
    set_logs_choice,
)
from bsel.app.uploads import LOG_TYPES, check_log_uploads, issues_frame
from bsel.logs import format_table_markdown

_FLASH = "bsel_logs_flash"
_ISSUES = "bsel_logs_issues"


def handle_log_upload(files: list[tuple[str, bytes]], zones: tuple[str, ...] | None) -> bool:
    """Validate uploaded CSVs; on success make them the session's logs, else keep the problems for display."""
    settings = get_settings()
    sources, issues = check_log_uploads(files, session_dir() / "logs", max_bytes=settings.max_csv_bytes, zones=zones)
    if issues:
        st.session_state[_ISSUES] = issues
        return False
    st.session_state.pop(_ISSUES, None)
    set_logs_choice(LogsChoice(tuple(sources), "upload"))
    st.session_state[_FLASH] = f"Using {len(sources)} uploaded file(s): {', '.join(s.name for s in sources)}."
    return True


def _show_issues() -> None:
    issues = st.session_state.get(_ISSUES)
    if not issues:
        return
    frame = issues_frame(issues)
    first = issues[0]
    st.error(
        f"The uploaded logs were not loaded: {len(issues)} problem(s). First: {first}. "
        "Each problem names the file, the CSV line (the header is line 1) and the column."
    )
    st.dataframe(frame, hide_index=True, width="stretch")


def _render() -> None:
    st.title("Logs")
    if _FLASH in st.session_state:
        st.success(st.session_state.pop(_FLASH))
    settings = get_settings()
    inputs = load_inputs("model", "logs")
    zones = inputs.zones

    with st.container(border=True):
        st.markdown("**Upload logs**")
        st.caption(
            f"One or more CSV files in the bsel log format (columns below), up to {settings.max_csv_mb:g} MB "
            "each: e.g. one file per zone or per period. They are checked together against the building's zones."
        )
        with st.expander("Log format: the columns"):
            st.markdown(format_table_markdown())
        files = st.file_uploader(
            "Log CSV files",
            type=list(LOG_TYPES),
            accept_multiple_files=True,
            key="log_upload",
            max_upload_size=max(1, math.ceil(settings.max_csv_mb)),  # the browser refuses larger files
        )
        c1, c2 = st.columns(2)
        if c1.button("Use these logs", type="primary", disabled=not files):
            if zones is None:
                st.error("Load a building first (Building page): the logs are checked against its zones.")
            elif handle_log_upload([(f.name, f.getvalue()) for f in files], zones):
                st.rerun()
        sample = sample_logs_for(get_building_choice().key) if not inputs.building.custom else LogsChoice()
        if sample.sources and inputs.logs_choice != sample:
            if c2.button(f"Use the bundled sample ({sample.sources[0].name})"):
                set_logs_choice(sample)
                st.session_state.pop(_ISSUES, None)
                st.rerun()
    _show_issues()

    if not require(inputs, "model", "logs"):
        return
    logs = inputs.logs
    s = logs.summary()
    st.subheader(inputs.logs_choice.label)
    c = st.columns(5)
    c[0].metric("Zones", s["n_zones"])
    c[1].metric("Days", f"{s['days']:.1f}")
    c[2].metric("Rows", f"{s['rows']:,}")
    c[3].metric("HVAC on", f"{100 * s['hvac_on_share']:.0f} %")
    c[4].metric("First day", s["start"][:10], help=f"{s['start']} to {s['end']} (start of the last step)")
    missing = sorted(set(zones or ()) - set(s["zones"]))
    if missing:
        st.warning(f"No logs for {len(missing)} of the building's zones (they get no selection): {', '.join(missing)}")

    per_zone = pd.DataFrame(
        {
            "zone": list(s["steps_per_zone"]),
            "steps": list(s["steps_per_zone"].values()),
            "HVAC-on steps (used by OPE)": [s["hvac_on_rows_per_zone"].get(z, 0) for z in s["steps_per_zone"]],
        }
    )
    distinct = logs.frame[logs.frame["hvac_on"] == 1].groupby("zone")["action"].nunique()
    per_zone["distinct logged actions"] = per_zone["zone"].map(distinct).fillna(0).astype(int)
    st.dataframe(per_zone, hide_index=True, width="stretch")
    if (per_zone["distinct logged actions"] <= 1).any():
        st.info(
            "Some zones log a single constant action while the air loop runs (the default controller): the "
            "estimators can then only compare policies near that action. The Rankings page reports the effective "
            "sample size and coverage per zone."
        )

    zone = st.selectbox("Zone to plot", s["zones"], key="logs_zone")
    st.plotly_chart(log_zone_figure(logs.zone_frame(zone), zone), width="stretch")


with page_guard("Logs"):
    _render()
