"""Validation: simulate the selection in EnergyPlus next to the building's own controller, in the background,
with real progress; energy and comfort against the default, per zone and over time; the run history."""

from __future__ import annotations

import datetime as dt

import pandas as pd
import streamlit as st

from bsel.app.charts import kpi_comparison_bar, timeseries_figure, zone_energy_bar
from bsel.app.context import load_inputs
from bsel.app.frame import page_guard
from bsel.app.jobs import cancel_job, read_job, start_job
from bsel.app.loaders import validation_detail, validation_groups
from bsel.app.state import K_JOB, K_LAST_VALIDATION, get_options, get_settings
from bsel.app.ui import show_error
from bsel.app.views import current_selection
from bsel.objective import get_objective
from bsel.sim.kpis import CARRIER_KPIS, END_USE_KPIS

_ENERGY = ("total_kwh", *CARRIER_KPIS, *END_USE_KPIS, "reheat_kwh")
_COMFORT = ("discomfort_kh", "discomfort_total_kh", "hours_outside_1k")
_PICKED = "bsel_validation_group"
_PERIOD_WARNINGS = "bsel_validation_period_warnings"  # about the period of the latest launch
#: KPI (results-store column) -> label shown on the page.
_KPI_LABELS = {
    "total_kwh": "HVAC energy, all carriers (kWh)",
    "hvac_electricity_kwh": "  of which electricity (kWh)",
    "gas_kwh": "  of which natural gas (kWh)",
    "district_heating_kwh": "  of which district heating (kWh)",
    "district_cooling_kwh": "  of which district cooling (kWh)",
    "other_fuels_kwh": "  of which other fuels (kWh)",
    "heating_kwh": "Heating end use, plant included (kWh)",
    "cooling_kwh": "Cooling end use (kWh)",
    "fan_kwh": "Fans (kWh)",
    "pumps_kwh": "Pumps (kWh)",
    "heat_rejection_kwh": "Heat rejection (kWh)",
    "humidification_kwh": "Humidification (kWh)",
    "heat_recovery_kwh": "Heat recovery (kWh)",
    "reheat_kwh": "VAV reheat coils, part of heating (kWh)",
    "total_kwh_m2": "HVAC energy per floor area (kWh/m2)",
    "discomfort_kh": "Discomfort, mean per zone (K*h)",
    "discomfort_total_kh": "Discomfort, all zones (K*h)",
    "hours_outside_1k": "Hours more than 1 K outside the setpoints (h)",
}


def _kpi_label(kpi: str) -> str:
    return _KPI_LABELS.get(kpi, kpi)


def _jobs_root():
    return get_settings().store_path.parent / "jobs"


def _launch_form(inputs, selection) -> None:
    options = get_options()
    logs = inputs.logs
    start_default = logs.start.date() if logs is not None else dt.date(2017, 1, 1)
    with st.form("validation_form"):
        c = st.columns(4)
        start = c[0].date_input(
            "First day", value=start_default, min_value=dt.date(2017, 1, 1), max_value=dt.date(2017, 12, 31)
        )
        days = c[1].number_input("Days", 1, 365, int(round(logs.days)) if logs is not None else 14)
        rotate = c[2].toggle(
            "Policy rotation",
            value=options.rotate,
            help="Re-select the policies each month from the simulated logs of the previous month.",
        )
        label = c[3].text_input("Label", value="")
        guard = st.toggle(
            "Guard: hand back to the building's own controller every zone whose policy does not help",
            value=True,
            help="One extra simulation per zone with a policy, in parallel, and one of the kept zones; Export then "
            "ships the guarded assignment.",
        )
        submitted = st.form_submit_button("Launch the validation", type="primary")
    if not submitted:
        return
    st.session_state[_PERIOD_WARNINGS] = _period_warnings(start, int(days), bool(rotate))
    settings = get_settings()
    params = {
        **inputs.building.task_params(),
        "selection": selection.to_dict(),
        "library_dir": str(settings.library_dir),
        "store_path": str(settings.store_path),
        "start": f"{start.month:02d}-{start.day:02d}",
        "days": int(days),
        "rotate": bool(rotate),
        "label": label or None,
        "objective": get_objective(options.reward).to_dict(),
        "guard": bool(guard) and not rotate,
    }
    try:
        job_id = start_job(_jobs_root(), "validation", params)
    except Exception as exc:  # noqa: BLE001
        show_error(exc, "The validation could not be started")
        return
    st.session_state[K_JOB] = job_id
    st.session_state.pop(_PICKED, None)
    st.rerun()


def _period_warnings(start: dt.date, days: int, rotate: bool) -> list[str]:
    """What an engineer should know about the chosen period before reading its results."""
    out = []
    if start.weekday() >= 5:
        out.append(
            f"The period starts on a {start.strftime('%A')}: the air loops are off most of the weekend, so the first "
            "days say little about the policies."
        )
    last = start + dt.timedelta(days=days - 1)
    if rotate and (last.year, last.month) == (start.year, start.month):
        out.append(
            "Policy rotation re-selects at the start of each calendar month: this period lies within one month, so "
            "nothing is re-selected and the result equals a validation without rotation."
        )
    if rotate:
        out.append("The guard checks one assignment: with rotation it is not run.")
    return out


@st.fragment(run_every=1.0)
def _job_progress(job_id: str) -> None:
    """Polls the worker's progress file once a second; a full rerun when the job ends shows its results."""
    status = read_job(_jobs_root(), job_id)
    if status.finished:
        st.rerun(scope="app")
    st.progress(status.fraction, text=f"Validation running, {100 * status.fraction:.0f} % overall: {status.message}")
    if st.button("Stop it", key=f"stop_{job_id}"):
        cancel_job(_jobs_root(), job_id)
        st.rerun(scope="app")


def _job_status() -> str | None:
    """Shows the session's latest job; returns its validation group id when it finished."""
    job_id = st.session_state.get(K_JOB)
    if not job_id:
        return None
    try:
        status = read_job(_jobs_root(), job_id)
    except FileNotFoundError:
        st.session_state.pop(K_JOB, None)
        return None
    if not status.finished:
        _job_progress(job_id)
        return None
    if status.state == "failed":
        st.error(f"The validation failed: {status.error}")
        return None
    result = status.result or {}
    st.session_state[K_LAST_VALIDATION] = result  # what Export ships (the guarded assignment)
    verdict = result.get("verdict") or {}
    text = (
        f"Validation finished in {result.get('wall_s', 0):.0f} s. The selection as picked {verdict.get('reason', '')}."
    )
    guarded = result.get("guarded")
    if guarded is None:
        (st.success if verdict.get("improvement") else st.warning)(text)
        return result.get("group_id")
    st.info(text)
    g = guarded.get("verdict") or {}
    kept = sum(p is not None for p in guarded.get("assignment", {}).values())
    line = (
        f"Guarded assignment ({kept} zone(s) keep a policy, {guarded.get('runs', 0)} extra simulations): "
        f"{g.get('summary', '')}. This is what Export ships."
    )
    (st.success if g.get("improvement") else st.warning)(line)
    if guarded.get("reverted") or guarded.get("notes"):
        with st.expander("Zones handed back to the default controller, and why"):
            rows = [{"Zone": z, "Reason": why} for z, why in guarded.get("reverted", {}).items()]
            rows += [{"Zone": z, "Reason": note} for z, note in guarded.get("notes", {}).items()]
            st.dataframe(pd.DataFrame(rows), hide_index=True, width="stretch")
    return result.get("group_id")


def _kpi_table(kpis: pd.DataFrame) -> pd.DataFrame | None:
    default = kpis[kpis["controller"] == "default"]
    selected = kpis[kpis["controller"] != "default"]
    if default.empty or selected.empty:
        return None
    cols = [c for c in (*_ENERGY, "total_kwh_m2", *_COMFORT) if c in kpis.columns]
    d = default[cols].iloc[0]
    if len(selected) > 1:
        from bsel.validation.rotation import sum_kpis

        s = pd.Series(sum_kpis(selected[cols + ["floor_area_m2"]].to_dict("records")))[cols]
    else:
        s = selected[cols].iloc[0]
    out = pd.DataFrame({"kpi": cols, "default": d.to_numpy(float), "selected": s.to_numpy(float)})
    out["change %"] = 100 * (out["selected"] - out["default"]) / out["default"].abs().where(out["default"] != 0)
    return out


def _show_group(group_id: str) -> None:
    settings = get_settings()
    detail = validation_detail(str(settings.store_path), group_id)
    kpis = detail["kpis"]
    if kpis.empty:
        st.info("This validation has no finished run yet.")
        return
    table = _kpi_table(kpis)
    if table is not None:
        from bsel.validation import verdict

        d = dict(zip(table["kpi"], table["default"], strict=True))
        s = dict(zip(table["kpi"], table["selected"], strict=True))
        if "total_kwh" in d and "discomfort_kh" in d:
            v = verdict(d, s)
            (st.success if v["improvement"] else st.warning)(
                ("Improvement: " if v["improvement"] else "Not an improvement: ") + v["reason"]
            )
        c = st.columns(4)
        for i, k in enumerate(("total_kwh", "gas_kwh", "hvac_electricity_kwh", "discomfort_kh")):
            row = table[table["kpi"] == k]
            if len(row):
                r = row.iloc[0]
                c[i].metric(
                    _kpi_label(k), f"{r['selected']:,.1f}", f"{r['change %']:+.1f} % vs default", delta_color="inverse"
                )
        shown = table.assign(kpi=table["kpi"].map(_kpi_label)).rename(columns={"kpi": "KPI"})
        st.dataframe(shown, hide_index=True, width="stretch")
    two = kpis.assign(controller=kpis["controller"].where(kpis["controller"] == "default", "selected"))
    two = two.groupby("controller", sort=False)[[c for c in (*_ENERGY, *_COMFORT) if c in two]].sum().reset_index()
    c1, c2 = st.columns(2)
    two = two.rename(columns=_KPI_LABELS)
    energy, comfort = [_kpi_label(k) for k in _ENERGY], [_kpi_label(k) for k in _COMFORT]
    c1.plotly_chart(kpi_comparison_bar(two, energy, "Energy (kWh)"), width="stretch")
    c2.plotly_chart(kpi_comparison_bar(two, comfort, "Comfort (K*h, h)"), width="stretch")

    zones = detail["zones"]
    if not zones.empty:
        zones = zones.assign(controller=zones["controller"].where(zones["controller"] == "default", "selected"))
        value_cols = [c for c in ("reheat_kwh", "cooling_kwh", "discomfort_kh", "hours_outside_1k") if c in zones]
        per_zone = zones.groupby(["zone", "controller"], sort=True)[value_cols].sum().reset_index()
        metric = st.selectbox("Per-zone result", value_cols, format_func=_kpi_label, key="validation_zone_metric")
        label = _kpi_label(metric)
        chart = zone_energy_bar(per_zone.rename(columns={metric: label}), label, f"{label} per zone")
        st.plotly_chart(chart, width="stretch")
    series = detail["timeseries"]
    if not series.empty:
        series = series.assign(controller=series["controller"].where(series["controller"] == "default", "selected"))
        zone = st.selectbox("Zone over time", sorted(series["zone"].unique()), key="validation_ts_zone")
        part = series[series["zone"] == zone]
        st.plotly_chart(timeseries_figure(part, ["zone_temp_c"], f"{zone}: zone temperature (degC)"), width="stretch")
        st.plotly_chart(timeseries_figure(part, ["action"], f"{zone}: minimum air-flow fraction"), width="stretch")
        energy = [c for c in ("reheat_kwh", "cooling_kwh", "fan_kwh") if c in series]
        total = series.groupby(["controller", "timestamp"], sort=True)[energy].sum().reset_index()
        total["hvac_kwh"] = total[energy].sum(axis=1)
        daily = total.set_index("timestamp").groupby("controller")["hvac_kwh"].resample("D").sum().reset_index()
        st.plotly_chart(
            timeseries_figure(daily, ["hvac_kwh"], "Building: daily reheat + cooling + fan energy (kWh)"),
            width="stretch",
        )


def _history(building: str, preferred: str | None) -> None:
    settings = get_settings()
    st.subheader("Run history")
    groups = validation_groups(str(settings.store_path), building)
    if groups.empty:
        st.info(f"No validation of {building} in the results store yet.")
        return
    st.dataframe(groups, hide_index=True, width="stretch")
    finished = groups[groups["status"] == "done"]["group_id"].tolist()
    if not finished:
        return
    default = preferred if preferred in finished else st.session_state.get(_PICKED, finished[0])
    index = finished.index(default) if default in finished else 0
    gid = st.selectbox("Show validation", finished, index=index, key="validation_group_pick")
    st.session_state[_PICKED] = gid
    _show_group(gid)


def _render() -> None:
    st.title("Validation")
    inputs = load_inputs()
    selection = current_selection(inputs, get_options())
    if selection is not None:
        st.caption(
            "Simulates the building twice over the period (default controller, then the selected policy per "
            "zone) in a background process; the results go to the results store. You can leave the page."
        )
        _launch_form(inputs, selection)
    for warning in st.session_state.get(_PERIOD_WARNINGS, []):
        st.warning(warning)
    finished_group = _job_status()
    try:
        _history(inputs.building.spec().key, finished_group)
    except Exception as exc:  # noqa: BLE001
        show_error(exc, "The run history could not be read")


with page_guard("Validation"):
    _render()
