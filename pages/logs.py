"""Logs: upload one or more BMS log CSVs, or import a BMS trend export with its point map (or keep the bundled
sample), see what they contain and where the imported columns came from, plot a zone."""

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
from bsel.app.trend_upload import (
    COMMON_TIMEZONES,
    import_trend_upload,
    point_map_template_csv,
    provenance_frame,
    segments_frame,
)
from bsel.app.ui import page_help
from bsel.app.uploads import LOG_TYPES, check_log_uploads, issues_frame
from bsel.energy import CARRIER_GROUPS
from bsel.logs import format_table_markdown
from bsel.logs.credit_basis import zones_by_reason
from bsel.logs.pointmap import ROLES

_FLASH = "bsel_logs_flash"
_ISSUES = "bsel_logs_issues"
_TREND_ISSUES = "bsel_trend_issues"
#: ``(log source, report)`` of the latest successful trend import of the session
_TREND_REPORT = "bsel_trend_report"
_TEMPLATE = "bsel_trend_template"
_OTHER_TZ = "another (type it)"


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


def handle_trend_upload(
    files: list[tuple[str, bytes]],
    point_map: tuple[str, bytes] | None,
    model,
    *,
    timezone: str,
    max_fill_minutes: int,
    absent_carriers: tuple[str, ...] = (),
) -> bool:
    """Import an uploaded trend export; on success its (longest gap-free) log becomes the session's logs and the
    provenance report is kept for display, else the problems are kept and nothing the session had is changed."""
    settings = get_settings()
    outcome = import_trend_upload(
        files,
        point_map,
        model,
        session_dir() / "logs",
        timezone=timezone,
        max_fill_minutes=max_fill_minutes,
        absent_carriers=absent_carriers,
        max_bytes=settings.max_csv_bytes,
    )
    if outcome.issues:
        st.session_state[_TREND_ISSUES] = outcome.issues
        return False
    st.session_state.pop(_TREND_ISSUES, None)
    st.session_state.pop(_ISSUES, None)
    source = outcome.sources[outcome.used]
    set_logs_choice(LogsChoice((source,), "upload"))
    st.session_state[_TREND_REPORT] = (source, outcome.report)
    n = len(outcome.sources)
    st.session_state[_FLASH] = f"Imported the trend export: using {source.name}" + (
        f" (the longest of the {n} logs a long gap split it into)." if n > 1 else "."
    )
    return True


def _show_issues() -> None:
    issues = st.session_state.get(_ISSUES)
    if not issues:
        return
    frame = issues_frame(issues)
    first = issues[0]
    st.error(
        f"The uploaded logs were not loaded: {len(issues)} problem(s). First: {page_help(str(first))}. "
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
    _trend_import(inputs)
    _show_issues()
    _show_trend_issues()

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

    imported = st.session_state.get(_TREND_REPORT)
    if imported and inputs.logs_choice.sources == (imported[0],):
        _show_provenance(imported[1])

    zone = st.selectbox("Zone to plot", s["zones"], key="logs_zone")
    st.plotly_chart(log_zone_figure(logs.zone_frame(zone), zone), width="stretch")


_TREND_HELP = """
A trend export is what the building automation system (BMS) writes when you export trended points. bsel reads
three layouts of CSV, one or several files:

- **wide**: a timestamp column, then one column per point (the point's name in the header);
- **long**: one row per sample, with columns `point`, `timestamp`, `value` and optionally `unit`;
- **one file per point**: each file has a timestamp column and one value column, named after the point (or
  `value`, and then the file's name without `.csv` is the point's name).

Several files may hold different points or consecutive periods. Timestamps without a UTC offset are read in the
time zone chosen below (daylight saving included); the logs are written in standard time, in 15-minute steps.
Samples of any interval are averaged, held or integrated per step by what the point measures; a point missing
for at most the gap-fill limit is filled and flagged (`x_filled`), a longer gap splits the logs there.

The **point map** is a CSV saying what each point of the export is: one row per point with the columns
`point` (its name in the export), `role` (what it measures, below), `zone` (the zone or air loop it belongs to,
empty for the building's points), `unit` (as the BMS writes it: `degF`, `CFM`, `kBtu/h`, `%RH`, ...),
`series` (`cumulative` for a meter reading that only grows) and, for a box's minimum flow setpoint, the box's
design maximum flow (`design_max`, `design_max_unit`). A point the import should skip gets the role `ignore`.
**Download a point-map template** below: it has one row per role of every zone, air loop and of the building,
with guesses from the export's point names where it could make them; check them, fill the rest, delete
nothing (rows left without a point are skipped).

Without an occupancy point for a zone, its occupancy comes from the building model's own schedules (the
`People` objects). The columns the export lacks are computed (e.g. the reheat energy from the box's air flow and
its discharge and supply air temperatures); the table shown after the import says where every column came from.
"""


def _roles_markdown() -> str:
    rows = ["| role | for | what |", "|---|---|---|"]
    optional = {"occupancy": " (optional: without it, from the building model's schedules)"}
    rows += [f"| `{r.name}` | {r.scope} | {r.description}{optional.get(r.name, '')} |" for r in ROLES]
    return "\n".join(rows)


def _timezone() -> str:
    c1, c2 = st.columns(2)
    options = [*COMMON_TIMEZONES, _OTHER_TZ]
    choice = c1.selectbox(
        "Time zone of the export",
        options,
        index=options.index("America/Los_Angeles"),
        key="trend_tz",
        help="Where the building is: timestamps without a UTC offset are read in this zone's local time.",
    )
    typed = c2.text_input("Other time zone (IANA name)", key="trend_tz_text", placeholder="e.g. Europe/Berlin")
    return typed.strip() if choice == _OTHER_TZ or typed.strip() else choice


def _trend_import(inputs) -> None:
    settings = get_settings()
    with st.container(border=True):
        st.markdown("**Import a BMS trend export**")
        st.caption(
            "The trend export of the building's BMS (one or several CSV files) and a point map saying what each "
            "point is; bsel converts the units, puts the samples on 15-minute steps and computes the log columns."
        )
        with st.expander("Trend exports and the point map"):
            st.markdown(_TREND_HELP)
            st.markdown(_roles_markdown())
        size = max(1, math.ceil(settings.max_csv_mb))
        files = st.file_uploader(
            "Trend export CSV files",
            type=list(LOG_TYPES),
            accept_multiple_files=True,
            key="trend_upload",
            max_upload_size=size,
        )
        pmap = st.file_uploader("Point map CSV", type=list(LOG_TYPES), key="trend_map_upload", max_upload_size=size)
        timezone = _timezone()
        c1, c2 = st.columns(2)
        fill = c1.number_input(
            "Gap-fill limit (minutes)",
            min_value=0,
            max_value=24 * 60,
            value=30,
            step=15,
            key="trend_fill",
            help="A point missing for at most this long is filled (and flagged); a longer gap splits the logs.",
        )
        absent = c2.multiselect(
            "Energy carriers the building does not use",
            list(CARRIER_GROUPS),
            key="trend_absent",
            help="Their zone energy columns are written as 0; a carrier neither metered nor listed is left out.",
        )
        c1, c2 = st.columns(2)
        if c1.button("Import the trend export", type="primary", disabled=not files, key="trend_import"):
            if inputs.model is None:
                st.error("Load a building first (Building page): the point map names its zones and air loops.")
            elif handle_trend_upload(
                [(f.name, f.getvalue()) for f in files],
                (pmap.name, pmap.getvalue()) if pmap is not None else None,
                inputs.model,
                timezone=timezone,
                max_fill_minutes=int(fill),
                absent_carriers=tuple(absent),
            ):
                st.rerun()
        if c2.button("Make a point-map template", disabled=inputs.model is None, key="trend_template"):
            data, why = point_map_template_csv(
                inputs.model, session_dir() / "trends", [(f.name, f.getvalue()) for f in files or ()], timezone
            )
            st.session_state[_TEMPLATE] = (data, why)
        template = st.session_state.get(_TEMPLATE)
        if template:
            if template[1]:
                st.warning(template[1])
            st.download_button(
                "Download the point-map template",
                template[0],
                file_name="point_map.csv",
                mime="text/csv",
                key="trend_template_download",
            )


def _show_trend_issues() -> None:
    issues = st.session_state.get(_TREND_ISSUES)
    if not issues:
        return
    st.error(
        f"The trend export was not imported: {len(issues)} problem(s). First: {page_help(str(issues[0]))}. Each "
        "problem names "
        "the file, the CSV line (the header is line 1) and the column or point-map field; the logs in use are "
        "unchanged."
    )
    st.dataframe(issues_frame(issues), hide_index=True, width="stretch")


def _show_provenance(report) -> None:
    with st.expander("Where the imported columns came from", expanded=True):
        st.caption(
            f"Timestamps without an offset read as {report.timezone}; the logs are in standard time "
            f"(UTC{report.standard_offset_h:+g} h). Point map: {report.point_map}."
        )
        if len(report.segments) > 1:
            st.warning(
                f"A gap longer than the gap-fill limit split the export into {len(report.segments)} logs; the "
                "session uses the longest."
            )
        st.dataframe(segments_frame(report), hide_index=True, width="stretch")
        st.dataframe(provenance_frame(report), hide_index=True, width="stretch")
        if report.gaps:
            st.markdown("**Gaps**")
            st.dataframe(pd.DataFrame([vars(g) for g in report.gaps]), hide_index=True, width="stretch")
        if report.ignored_points:
            st.caption(f"Ignored points: {', '.join(report.ignored_points)}")
        if report.model_only_zones:
            by_reason = zones_by_reason(report.model_only_zones)
            st.warning(
                f"{len(report.model_only_zones)} zone(s) have no credit under the whole-building objectives from "
                "these points: their picks rest on the model alone (the Selection page names them; validation "
                "judges them).\n\n" + "\n\n".join(f"**{', '.join(z)}**: {why}" for why, z in by_reason.items())
            )


with page_guard("Logs"):
    _render()
