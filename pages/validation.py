"""Validation: simulate the selection in EnergyPlus next to the building's own controller, in the background,
with real progress; energy and comfort against the default, per zone and over time; the run history."""

from __future__ import annotations

import dataclasses
import datetime as dt
import json

import numpy as np
import pandas as pd
import streamlit as st

from bsel.app.charts import building_energy_figure, kpi_comparison_bar, timeseries_figure, zone_energy_bar
from bsel.app.context import load_inputs
from bsel.app.frame import page_guard
from bsel.app.jobs import list_jobs, read_job, start_job
from bsel.app.labels import plain_verdict, policy_labels, refinement_start_label
from bsel.app.loaders import validation_detail, validation_groups, validation_runs
from bsel.app.state import (
    K_JOB,
    K_LAST_VALIDATION,
    get_options,
    get_settings,
    selection_library_folders,
    set_options,
)
from bsel.app.ui import job_progress, show_error
from bsel.app.validation_view import (
    SHIPPED,
    guard_tables,
    history_table,
    label_runs,
    period_advice,
    saving_text,
    shipped_counts,
)
from bsel.app.views import current_selection
from bsel.objective import get_objective
from bsel.sim.kpis import CARRIER_KPIS, END_USE_KPIS
from bsel.validation.baseline import anchor_offer

_ENERGY = ("total_kwh", *CARRIER_KPIS, *END_USE_KPIS, "reheat_kwh")
_COMFORT = ("discomfort_kh", "discomfort_total_kh", "hours_outside_1k")
_VENTILATION = ("ventilation_short_h", "ventilation_worst_shortfall")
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
    "not_itemised_kwh": "HVAC energy not itemised by end use (kWh)",
    "reheat_kwh": "VAV reheat coils, part of heating (kWh)",
    "total_kwh_m2": "HVAC energy per floor area (kWh/m2)",
    "discomfort_kh": "Discomfort, mean per zone (K*h)",
    "discomfort_total_kh": "Discomfort, all zones (K*h)",
    "hours_outside_1k": "Hours more than 1 K outside the setpoints (h)",
    "ventilation_short_h": "Outdoor air below the requirement (occupied zone-hours)",
    "ventilation_worst_shortfall": "Worst outdoor-air shortfall (fraction of the requirement)",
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
        c2 = st.columns([3, 1])
        refine = c2[0].toggle(
            "Refine in the model: try, zone by zone, the building's own minimum, constant fractions above the zone's "
            "ventilation floor and the zone's picked policy, keeping each change that saves energy "
            "within the comfort tolerance",
            value=True,
            help="The search starts from the best of the pick, the same fraction in every zone and the default "
            "controller; every simulation is stored. A 15-zone building needs about 100-300 month simulations.",
        )
        budget = c2[1].number_input("Most simulations", 10, 2000, 300, step=10)
        baseline = st.toggle(
            "Reference: also simulate the same fixed minimum fraction in every zone (0.1 ... 1.0)",
            value=False,
            help="Ten more simulations, in parallel; the best fixed fraction is shown beside the default and the "
            "selected policies: the headroom a simple setting already gives.",
        )
        submitted = st.form_submit_button("Launch the validation", type="primary")
    if not submitted:
        return
    st.session_state[_PERIOD_WARNINGS] = _period_warnings(start, int(days), bool(rotate), logs)
    settings = get_settings()
    params = {
        **inputs.building.task_params(),
        "selection": selection.to_dict(),
        "library_folders": selection_library_folders(selection, settings),
        "store_path": str(settings.store_path),
        "start": f"{start.month:02d}-{start.day:02d}",
        "days": int(days),
        "rotate": bool(rotate),
        "label": label or None,
        "objective": get_objective(options.reward).to_dict(),
        "guard": bool(guard) and not rotate,
        "refine": bool(refine) and not rotate,
        "refine_budget": int(budget),
        "baseline": bool(baseline),
    }
    try:
        job_id = start_job(_jobs_root(), "validation", params)
    except Exception as exc:  # noqa: BLE001
        show_error(exc, "The validation could not be started")
        return
    st.session_state[K_JOB] = job_id
    st.session_state.pop(_PICKED, None)
    st.rerun()


def _period_warnings(start: dt.date, days: int, rotate: bool, logs=None) -> list[str]:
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
    advice = period_advice(days, logs.days if logs is not None else None, str(logs.start.date()) if logs else None)
    if advice:
        out.append(advice)
    return out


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
        job_progress(_jobs_root(), job_id, "Validation running")
        return None
    if status.state == "failed":
        st.error(f"The validation failed: {status.error}")
        return None
    result = status.result or {}
    st.session_state[K_LAST_VALIDATION] = result  # what Export ships (the guarded assignment)
    verdict = result.get("verdict") or {}
    text = (
        f"Validation finished in {result.get('wall_s', 0):.0f} s. The selection as picked "
        f"{plain_verdict(str(verdict.get('reason', '')))}."
    )
    guarded = result.get("guarded")
    if guarded is None:
        (st.success if verdict.get("improvement") else st.warning)(text)
        return result.get("group_id")
    st.info(text)
    refined = result.get("refined")
    if refined:
        st.info(_refinement_line(refined, result.get("default") or {}))
    g = guarded.get("verdict") or {}
    counts = shipped_counts(result)
    to_default = counts["refined_to_default"]
    line = (
        f"Guarded assignment ({counts['kept']} zone(s) keep a policy or a constant fraction, "
        f"{counts['handed_back']} handed back by the guard"
        + (f", {to_default} set to the building's own controller by the refinement" if to_default else "")
        + f", {guarded.get('runs', 0)} extra simulations): "
        f"{plain_verdict(str(g.get('summary', '')))}. This is what Export ships."
    )
    (st.success if g.get("improvement") else st.warning)(line)
    return result.get("group_id")


def _guard_sections(guarded: dict, names: dict[str, str]) -> None:
    """The zones the guard handed back, with why, apart from the notes on zones that keep their assignment."""
    back, notes = guard_tables(guarded, names)
    if len(back):
        with st.expander(f"Zones handed back to the building's own controller ({len(back)}), and why"):
            st.dataframe(back, hide_index=True, width="stretch", key="validation_handed_back")
    else:
        st.caption("The guard handed no zone back to the building's own controller.")
    if len(notes):
        with st.expander(f"Notes on zones that keep their assignment ({len(notes)})"):
            st.dataframe(notes, hide_index=True, width="stretch", key="validation_guard_notes")


def _ventilation_line(data: dict[str, dict[str, float]]) -> str:
    """Ventilation in plain words: the occupied zone-hours each controller left a zone short of outdoor air."""

    def hours(k: dict) -> str:
        v = k.get("ventilation_short_h")
        try:
            v = float(v)
        except (TypeError, ValueError):
            return "not recorded (the model states no outdoor-air requirement)"
        return f"{v:,.2f} occupied zone-hours" if np.isfinite(v) else "not recorded (no requirement in the model)"

    parts = [f"{c}: {hours(k)}" for c, k in data.items()]
    return (
        "Outdoor air below the requirement (each zone's DesignSpecification:OutdoorAir, while occupied and its air "
        "loop runs): " + "; ".join(parts) + ". A result may not leave zones short for longer than the default does."
    )


def _refinement_line(refined: dict, default: dict) -> str:
    """One sentence on the refinement in the model: runs, start, moves and its energy against the default."""
    kpis = refined.get("kpis") or {}
    change = saving_text(kpis.get("objective_energy"), default.get("objective_energy"), "objective energy")
    state = "converged" if refined.get("converged") else "stopped at its simulation budget"
    return (
        f"Refinement in the model: {refined.get('runs', 0)} of at most {refined.get('budget', 0)} simulations, "
        f"{state}; it started from {refinement_start_label(refined.get('start'))} and made "
        f"{len(refined.get('moves') or [])} change(s): "
        f"it {change} against the default controller, discomfort {_fmt(kpis.get('discomfort_kh'))} K*h "
        f"(limit {_fmt(refined.get('discomfort_limit_kh'))} K*h)."
    )


#: What the per-zone chart can show (zone-results column -> label); the loop's cooling is not a zone's own.
_ZONE_METRICS = {
    "hvac_kwh": "Share of the building's HVAC energy (kWh; the zones add up to the total)",
    "reheat_kwh": "VAV reheat coil (kWh)",
    "discomfort_kh": "Discomfort (K*h)",
    "hours_outside_1k": "Hours more than 1 K outside the setpoints (h)",
    "ventilation_short_h": "Outdoor air below the requirement (occupied zone-hours)",
    "ventilation_worst_shortfall": "Worst outdoor-air shortfall (fraction of the requirement)",
}


def _fmt(value, digits: int = 2) -> str:
    """A number for the page, or a stated absence (never "nan")."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "not recorded"
    return f"{v:,.{digits}f}" if np.isfinite(v) else "not recorded"


def _change(value, base) -> float:
    """Relative change in %, NaN when the reference is zero or missing."""
    try:
        v, b = float(value), float(base)
    except (TypeError, ValueError):
        return float("nan")
    return 100 * (v - b) / abs(b) if np.isfinite(v) and np.isfinite(b) and b != 0 else float("nan")


def _fmt_change(value, base) -> str:
    c = _change(value, base)
    return f"{c:+.1f} %" if np.isfinite(c) else "n/a"


def _columns_kpis(kpis: pd.DataFrame, extras: dict[str, dict]) -> dict[str, dict[str, float]]:
    """KPIs per controller: ``default``, ``selected`` (rotation periods summed) and the extras (guarded, best
    fixed fraction) of the validation's report; without a report, the stored run of the assignment that ships
    (controller :data:`SHIPPED`) stands for ``guarded``."""
    default = kpis[kpis["controller"] == "default"]
    selected = kpis[kpis["controller"].isin(("selected", "rotation"))]
    if default.empty or selected.empty:
        return {}
    cols = [c for c in kpis.columns if c not in ("run_id", "controller")]
    if len(selected) > 1:
        from bsel.validation.rotation import sum_kpis

        s = sum_kpis(selected[cols].to_dict("records"))
    else:
        s = selected[cols].iloc[0].to_dict()
    shipped = kpis[kpis["controller"] == SHIPPED]
    stored = {SHIPPED: shipped[cols].iloc[0].to_dict()} if len(shipped) and SHIPPED not in extras else {}
    return {"default": default[cols].iloc[0].to_dict(), "selected": dict(s), **stored, **extras}


def _breakdown_rows() -> list[str]:
    return [
        "total_kwh",
        *CARRIER_KPIS,
        *END_USE_KPIS,
        "not_itemised_kwh",
        "reheat_kwh",
        "total_kwh_m2",
        *_COMFORT,
        *_VENTILATION,
    ]


def _with_remainder(k: dict[str, float]) -> dict[str, float]:
    """``not_itemised_kwh``: the total minus its end uses (kWh), so that the table says what it does not itemise."""
    out = dict(k)
    uses = [k.get(u) for u in END_USE_KPIS]
    if all(u is not None and np.isfinite(float(u)) for u in uses) and k.get("total_kwh") is not None:
        out["not_itemised_kwh"] = float(k["total_kwh"]) - sum(float(u) for u in uses)
    return out


def _kpi_table(by_controller: dict[str, dict[str, float]]) -> pd.DataFrame:
    """The KPI table as the page shows it: one row per KPI, the value of each controller and its change vs the
    default, all as text ("not recorded" / "n/a" for what is missing)."""
    data = {c: _with_remainder(k) for c, k in by_controller.items()}
    rows = []
    for kpi in _breakdown_rows():
        if all(kpi not in k for k in data.values()):
            continue
        row = {"KPI": _kpi_label(kpi)}
        for c, k in data.items():
            row[c] = _fmt(k.get(kpi))
            if c != "default":
                row["change %" if c == "selected" else f"{c}: change %"] = _fmt_change(
                    k.get(kpi), data["default"].get(kpi)
                )
        rows.append(row)
    return pd.DataFrame(rows)


def _reports() -> dict[str, dict]:
    """Group id -> the ``bsel-validation/1`` report of every finished validation job (the guard's decision and
    the reference are not in the results store), the session's latest one included."""
    out = {}
    for job in list_jobs(_jobs_root(), "validation"):
        if job.state == "done" and isinstance(job.result, dict) and job.result.get("group_id"):
            out.setdefault(job.result["group_id"], job.result)
    latest = st.session_state.get(K_LAST_VALIDATION) or {}
    if latest.get("group_id"):
        out[latest["group_id"]] = latest
    return out


def _report(group_id: str) -> dict | None:
    return _reports().get(group_id)


def _session_extras(group_id: str) -> tuple[dict[str, dict], list[str]]:
    """The guarded assignment and the best fixed fraction of the validation ``group_id`` from its report (they are
    not in the results store), with lines saying what they are."""
    report = _report(group_id) or {}
    if not report:
        return {}, []
    extras, notes = {}, []
    guarded = report.get("guarded")
    if guarded and guarded.get("kpis"):
        extras["guarded"] = dict(guarded["kpis"])
        notes.append(
            "guarded: the assignment the guard keeps ("
            + {
                "selected": "every zone's pick",
                "kept zones": "the zones whose pick helps",
                "refined": "the refined assignment",
                "default": "no zone",
            }.get(guarded.get("choice"), str(guarded.get("choice")))
            + "), what Export ships"
        )
    baseline = report.get("baseline")
    if baseline:
        best = baseline.get("best")
        if best:
            extras["best fixed fraction"] = dict(best)
            notes.append(
                f"best fixed fraction: the same minimum air-flow fraction {best['fraction']:.1f} in every zone, the "
                f"lowest energy of the fractions 0.1 ... 1.0 that keep comfort within the tolerance of the default"
            )
        else:
            notes.append(
                "best fixed fraction: none of the fixed fractions 0.1 ... 1.0 beats the default controller over this "
                "period (the policies have no easy headroom to beat)"
            )
    return extras, notes


def _energy_chart(data: dict[str, dict[str, float]]):
    """Total and end uses per controller (kWh); the end-use bars of a controller add up to its total bar.
    Returns the figure and the parts left out (zero in every run)."""
    parts = ["total_kwh", *END_USE_KPIS, "not_itemised_kwh"]
    rows = []
    for c, k in data.items():
        k = _with_remainder(k)
        rows.append({"controller": c, **{p: float(k[p]) for p in parts if p in k and k[p] is not None}})
    frame = pd.DataFrame(rows)
    used = [p for p in parts if p in frame and (frame[p].abs() > 1e-9).any()]
    labels = {p: _END_USE_SHORT.get(p, p) for p in used}
    fig = kpi_comparison_bar(
        frame.rename(columns=labels), [labels[p] for p in used], "HVAC energy: total and end uses (kWh)", "kWh"
    )
    return fig, [p for p in parts if p not in used and p in frame]


_END_USE_SHORT = {
    "total_kwh": "Total",
    "heating_kwh": "Heating",
    "cooling_kwh": "Cooling",
    "fan_kwh": "Fans",
    "pumps_kwh": "Pumps",
    "heat_rejection_kwh": "Heat rejection",
    "humidification_kwh": "Humidification",
    "heat_recovery_kwh": "Heat recovery",
    "not_itemised_kwh": "Not itemised",
}


def _offer_anchor(data: dict[str, dict[str, float]]) -> None:
    """When the best fixed fraction beats what the validation would ship, say so and offer to select again anchored
    at it (docs/METHOD.md 5.6)."""
    offer = anchor_offer(data)
    if offer is None:
        return
    fraction, text = offer
    st.info(text)
    if st.button(f"Select again, anchored at {fraction:g}", key="validation_anchor"):
        set_options(dataclasses.replace(get_options(), anchor=fraction))
        st.switch_page("pages/selection.py")


def _verdicts(data: dict[str, dict[str, float]], report: dict | None, config: dict) -> None:
    """The verdicts as the validation judged them: the raw pick's and, when the guard ran, the shipped one's (from
    the report); without a report, the pick's by the objective the runs were made with."""
    if report:
        v = report.get("verdict") or {}
        picked = ("Improvement: " if v.get("improvement") else "Not an improvement: ") + "the selected assignment "
        picked += "as picked " + plain_verdict(str(v.get("reason", "")))
        guarded = report.get("guarded")
        if guarded:
            st.info(picked + ".")
            g = guarded.get("verdict") or {}
            (st.success if g.get("improvement") else st.warning)(
                f"What ships (the guarded assignment): {plain_verdict(str(g.get('summary', '')))}."
            )
        else:
            (st.success if v.get("improvement") else st.warning)(picked + ". This is what Export ships.")
        return
    from bsel.objective import Objective
    from bsel.validation import verdict

    d, s = data["default"], data["selected"]
    if "total_kwh" in d and "discomfort_kh" in d:
        objective = Objective.from_dict(config["objective"]) if config.get("objective") else get_objective()
        v = verdict(d, s, objective=objective)
        (st.success if v["improvement"] else st.warning)(
            ("Improvement: " if v["improvement"] else "Not an improvement: ") + plain_verdict(v["reason"])
        )


def _show_group(group_id: str, days: int | None, announced: bool = False) -> None:
    """One validation: its verdicts (unless ``announced``: the finished job's message above already says them), the
    guard's decision, KPIs, charts."""
    settings = get_settings()
    report = _report(group_id)
    runs = validation_runs(str(settings.store_path), group_id)
    names = label_runs(runs, report)
    extra = tuple(r for r, n in names.items() if r not in set(runs.loc[runs["kind"] == "validation", "run_id"]))
    detail = validation_detail(str(settings.store_path), group_id, extra)
    kpis = detail["kpis"]
    if kpis.empty:
        st.info("This validation has no finished run yet.")
        return
    inputs_logs = load_inputs().logs
    advice = period_advice(
        days,
        inputs_logs.days if inputs_logs is not None else None,
        str(inputs_logs.start.date()) if inputs_logs is not None else None,
    )
    if advice:
        st.warning(advice)
    extras, notes = _session_extras(group_id)
    data = _columns_kpis(kpis, extras)
    if data:
        config = json.loads(runs["config_json"].iloc[-1] or "{}") if len(runs) else {}
        if not announced:
            _verdicts(data, report, config)
        if report and report.get("guarded"):
            library = load_inputs().library
            _guard_sections(report["guarded"], policy_labels(library.manifest) if library is not None else {})
        shown = SHIPPED if SHIPPED in data else "selected"
        d, s = data["default"], data[shown]
        c = st.columns(4)
        for i, k in enumerate(("total_kwh", "gas_kwh", "hvac_electricity_kwh", "discomfort_kh")):
            if k in s:
                change = _change(s.get(k), d.get(k))
                c[i].metric(
                    _kpi_label(k),
                    _fmt(s.get(k), 1),
                    f"{change:+.1f} % vs default" if np.isfinite(change) else None,
                    delta_color="inverse",
                )
                if not np.isfinite(change):
                    c[i].caption("change vs default: n/a (the default's value is zero)")
        st.caption(
            "The figures above are those of "
            + ("the guarded assignment, the one Export ships." if shown == SHIPPED else "the selected assignment.")
        )
        st.dataframe(_kpi_table(data), hide_index=True, width="stretch", key="validation_kpi_table")
        st.caption(_ventilation_line(data))
        st.caption(
            "The carriers add up to the total, and so do the end uses (Heating includes the plant: a boiler's "
            "fuel; its pumps are under Pumps); 'not itemised' is what the end uses leave of the total. VAV reheat "
            "is the reheat coils' energy, already inside Heating, so it is not added again. "
            + ("; ".join(notes) + "." if notes else "")
        )
        _offer_anchor(data)
        fig, left_out = _energy_chart(data)
        c1, c2 = st.columns(2)
        c1.plotly_chart(fig, width="stretch", key="validation_energy_chart")
        if left_out:
            c1.caption("Left out, zero in every run: " + ", ".join(_END_USE_SHORT.get(p, p) for p in left_out) + ".")
        comfort = pd.DataFrame([{"controller": c, **{k: v.get(k) for k in _COMFORT}} for c, v in data.items()])
        comfort = comfort.rename(columns=_KPI_LABELS)
        c2.plotly_chart(
            kpi_comparison_bar(comfort, [_kpi_label(k) for k in _COMFORT], "Comfort (K*h, h)", number_format=",.2f"),
            width="stretch",
            key="validation_comfort_chart",
        )
    _per_zone(detail["zones"], names, report)
    _over_time(detail["timeseries"], names, report)


def _relabel(frame: pd.DataFrame, names: dict[str, list[str]]) -> pd.DataFrame:
    """Rows of each run once per controller name it stands for (default, selected, guarded)."""
    parts = [frame[frame["run_id"] == r].assign(controller=n) for r, ns in names.items() for n in ns]
    parts = [p for p in parts if len(p)]
    return pd.concat(parts, ignore_index=True) if parts else frame.iloc[0:0]


def _shipped_note(names: dict[str, list[str]], report: dict | None, what: str) -> str | None:
    """Why the shipped assignment is not on a chart, or what it equals; ``None`` when there is nothing to say."""
    if not report or not report.get("guarded"):
        return None
    both = [ns for ns in names.values() if SHIPPED in ns]
    if not both:
        return (
            f"The guarded assignment (what Export ships) is not on the {what}: this validation stored no run of it "
            "(it was made before bsel stored one); its totals are in the table above."
        )
    if len(both[0]) > 1:
        return f"guarded (what Export ships) is the {both[0][0]} assignment itself, so their bars are the same."
    return None


def _per_zone(zones: pd.DataFrame, names: dict[str, list[str]], report: dict | None) -> None:
    if zones.empty:
        return
    zones = _relabel(zones, names)
    value_cols = [c for c in _ZONE_METRICS if c in zones and zones[c].notna().any()]
    per_zone = zones.groupby(["zone", "controller"], sort=True)[value_cols].sum(min_count=1).reset_index()
    metric = st.selectbox("Per-zone result", value_cols, format_func=_ZONE_METRICS.get, key="validation_zone_metric")
    label = _ZONE_METRICS[metric]
    if (per_zone[metric].fillna(0).abs() < 1e-9).all():
        st.info(f"{label}: zero in every zone over this period.")
    else:
        sums = per_zone.groupby("controller", sort=False)[metric].sum()
        title = f"{label.split(' (')[0]} per zone"
        if metric == "hvac_kwh":
            title += " (sums: " + ", ".join(f"{c} {v:,.2f} kWh" for c, v in sums.items()) + ")"
        chart = zone_energy_bar(per_zone.rename(columns={metric: label}), label, title)
        st.plotly_chart(chart, width="stretch", key="validation_zone_chart")
    note = _shipped_note(names, report, "per-zone chart")
    if note:
        st.caption(note)


def _over_time(series: pd.DataFrame, names: dict[str, list[str]], report: dict | None) -> None:
    if series.empty:
        return
    series = _relabel(series, names)
    zone = st.selectbox("Zone over time", sorted(series["zone"].unique()), key="validation_ts_zone")
    part = series[series["zone"] == zone]
    st.plotly_chart(timeseries_figure(part, ["zone_temp_c"], f"{zone}: zone temperature (degC)"), width="stretch")
    st.plotly_chart(timeseries_figure(part, ["action"], f"{zone}: minimum air-flow fraction"), width="stretch")
    _building_over_time(series)
    if report and report.get("guarded") and SHIPPED not in set(series["controller"]):
        st.caption(
            "The guarded assignment (what Export ships) is not on these charts: no stored run of this validation "
            "holds its time series (it was made before bsel stored one). Its totals are in the table above."
        )


def _building_over_time(series: pd.DataFrame) -> None:
    """The building's HVAC energy over time from the zones' step shares (they add up to the metered total): per
    hour for a run of up to two days, per day otherwise."""
    if "hvac_kwh" not in series or series["hvac_kwh"].isna().all():
        st.info(
            "The building's energy over time is not shown: this run's time series were recorded without the zones' "
            "shares of the HVAC energy (run it again to see them)."
        )
        return
    ts = pd.to_datetime(series["timestamp"])
    span_days = (ts.max() - ts.min()) / pd.Timedelta(days=1)
    hourly = span_days < 2.0
    period, freq = ("hour", "h") if hourly else ("day", "D")
    steps = series.assign(timestamp=ts).groupby(["controller", "timestamp"], sort=True)["hvac_kwh"].sum()
    binned = steps.reset_index().set_index("timestamp").groupby("controller", sort=False)["hvac_kwh"].resample(freq)
    binned = binned.sum().reset_index()
    totals = binned.groupby("controller", sort=False)["hvac_kwh"].sum()
    title = f"Building HVAC energy per {period} (kWh); totals: " + ", ".join(
        f"{c} {v:,.2f} kWh" for c, v in totals.items()
    )
    st.plotly_chart(building_energy_figure(binned, period, title), width="stretch", key="validation_time_chart")
    st.caption(
        "Each bar is the sum of the zones' shares of the building's metered HVAC energy (fans, cooling and plant "
        "shared by air flow, counted once), so the bars of a controller add up to its total in the table."
    )


def _history(building: str, preferred: str | None) -> None:
    settings = get_settings()
    st.subheader("Run history")
    groups = validation_groups(str(settings.store_path), building)
    if groups.empty:
        st.info(f"No validation of {building} in the results store yet.")
        return
    table = history_table(groups, _reports())
    st.dataframe(table, hide_index=True, width="stretch", key="validation_history")
    st.caption(
        "Simulations: every run of the validation (the default and the selected assignment, or one per month with "
        "rotation; the refinement's; the guard's; the run of what ships, stored with its time series when the "
        "guard ships an assignment no other run holds; the fixed-fraction reference's). The guard's and the "
        "reference's are known from the validation's report, which this app keeps for the validations it ran."
    )
    finished = groups[groups["status"] == "done"]["group_id"].tolist()
    if not finished:
        return
    names = dict(zip(table["id"], table["validation"], strict=True))
    default = preferred if preferred in finished else st.session_state.get(_PICKED, finished[0])
    index = finished.index(default) if default in finished else 0
    gid = st.selectbox(
        "Show validation", finished, index=index, format_func=lambda g: names.get(g, g), key="validation_group_pick"
    )
    st.session_state[_PICKED] = gid
    days = groups.loc[groups["group_id"] == gid, "days"].iloc[0]
    _show_group(gid, int(days) if days is not None and days == days else None, announced=gid == preferred)


def _render() -> None:
    st.title("Validation")
    inputs = load_inputs()
    selection = current_selection(inputs, get_options())
    if selection is not None:
        st.caption(
            "Simulates the building over the period with its own controller and with the selected policy per "
            "zone, then (when switched on) refines the pick in the model and lets the guard hand back the zones "
            "where it does not help, in a background process; every run goes to the results store. You can leave "
            "the page."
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
