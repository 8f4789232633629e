"""Importing a BMS trend export into bsel logs: :func:`import_trends` (``bsel logs import``).

The export (:mod:`bsel.logs.trends`) and the point map (:mod:`bsel.logs.pointmap`) are read and checked, every
mapped point is converted to SI with pint and resampled onto 15-minute standard-time steps by its role
(:mod:`bsel.logs.resample`), short gaps are filled and flagged, long gaps split the logs, and the log columns the
export lacks are derived by the formulas below. The result is one :class:`~bsel.logs.LogTable` per gap-free
segment, validated like any log file, and an :class:`~bsel.logs.import_report.ImportReport` saying where every
column came from. ``docs/IMPORT.md`` is the engineer's description.

Formulas (per zone and step):

- ``reheat_kwh = max(0, rho * cp * V * (T_discharge - T_supply)) * 15 min``, with the box's mean air flow ``V``,
  its discharge temperature and its air loop's supply temperature, and standard air ``rho = 1.204 kg/m3``,
  ``cp = 1006 J/(kg K)`` (:data:`AIR_DENSITY`, :data:`AIR_SPECIFIC_HEAT`); or the integral of a reheat power point;
- ``action = min_flow_setpoint / design_max`` (or a ``min_flow_fraction`` point), clipped to [0, 1], 0 while the
  air loop is off;
- ``hvac_on = fan_status >= 0.5`` of the zone's air loop (or its fan power > 0);
- ``occupied = occupancy >= 0.5``, or, for a zone without an occupancy point, from the model's ``People``
  schedules (:func:`bsel.sim.schedules.zone_occupancy`: 1 where a schedule is above 0 at the step's start);
- ``zone_<carrier>_kwh``: the building's HVAC meter of the carrier split over the zones by
  :func:`bsel.sim.attribution.split_zone_energy` (own electric or fuel reheat, the rest by the boxes' air flow);
  a meter read more coarsely than the step is first spread over its steps by ``ImportConfig.meter_spread``
  (:mod:`bsel.logs.meters`: the heating carriers by the heating proxy, each reading interval's energy kept).

A zone without the points to derive its reheat is left out of the logs; it, and every zone when a carrier's share
or the setpoints cannot be written, is named in the report's ``model_only_zones``: its credit under the
whole-building objectives rests on the model alone (:mod:`bsel.logs.credit_basis`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np
import pandas as pd

from bsel.energy import CARRIER_BY_KEY, CARRIER_GROUPS, group_column
from bsel.logs.errors import LogIssue, TrendImportError
from bsel.logs.import_report import ColumnProvenance, GapRecord, ImportReport
from bsel.logs.loader import LogTable
from bsel.logs.meters import (
    DEFAULT_SPREAD,
    HEATING_CARRIERS,
    SPREAD_RULES,
    heating_proxy,
    spread_by_weights,
    spread_rule_text,
)
from bsel.logs.pointmap import IGNORE, ROLE_BY_NAME, MappedPoint, PointMap, read_point_map
from bsel.logs.resample import StepValues, fill_gaps, to_steps
from bsel.logs.schema import STEP_MINUTES
from bsel.logs.trends import PointSeries, read_trends, standard_offset
from bsel.logs.units import UnitError, convert, parse_unit, registry
from bsel.sim.attribution import split_zone_energy
from bsel.sim.model import ModelError
from bsel.sim.schedules import zone_occupancy

__all__ = ["AIR_DENSITY", "AIR_SPECIFIC_HEAT", "ImportConfig", "ImportResult", "import_trends"]

#: Standard air density (dry air at 20 degC, 101.325 kPa), for the reheat formula.
AIR_DENSITY = "1.204 kg/m**3"
#: Specific heat of air at constant pressure, for the reheat formula.
AIR_SPECIFIC_HEAT = "1006 J/kg/K"
_STEP = np.timedelta64(STEP_MINUTES, "m")


@dataclass(frozen=True)
class ImportConfig:
    """Options of a trend import.

    Attributes
    ----------
    timezone : IANA time zone of timestamps without a UTC offset (``"America/Los_Angeles"``).
    max_fill_minutes : longest run of missing steps of a point that is filled (and flagged); longer runs split
        the logs there.
    max_meter_interval_hours : longest meter reading interval spread over its steps (24: daily gas readings).
    absent_carriers : carrier groups (``electricity``, ``natural_gas``, ...) the building does not use: their
        zone columns are written as 0 (stated in the report). A carrier neither metered nor listed is not written.
    meter_spread : how a meter reading coarser than a step is spread over its steps (:mod:`bsel.logs.meters`):
        ``"heating"`` (the heating carriers in proportion to the heating proxy, the others evenly) or ``"even"``.
    """

    timezone: str
    max_fill_minutes: int = 30
    max_meter_interval_hours: float = 24.0
    absent_carriers: tuple[str, ...] = ()
    meter_spread: str = DEFAULT_SPREAD

    def __post_init__(self) -> None:
        if self.meter_spread not in SPREAD_RULES:
            raise TrendImportError(
                [
                    LogIssue(
                        "ImportConfig",
                        None,
                        "meter_spread",
                        f"'{self.meter_spread}' is not a spread rule; choose one of {', '.join(SPREAD_RULES)}",
                    )
                ]
            )


@dataclass(eq=False)
class ImportResult:
    """The imported logs (one table per gap-free segment, in time order) and the provenance report."""

    logs: list[LogTable]
    report: ImportReport

    def write(self, out: str | Path) -> list[Path]:
        """Write each log as CSV (``out``, or ``out_1.csv``, ``out_2.csv``, ... for several segments) and the
        report as JSON beside it (``<out>.import.json``); returns the paths written."""
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        paths = (
            [out]
            if len(self.logs) == 1
            else [out.with_name(f"{out.stem}_{k}{out.suffix}") for k in range(1, len(self.logs) + 1)]
        )
        for table, path in zip(self.logs, paths, strict=True):
            table.to_csv(path)
        report = out.with_suffix(".import.json")
        report.write_text(self.report.to_json())
        return [*paths, report]


def _reheat_factor() -> float:
    """kWh per step per (m3/s * K) of the reheat formula, by pint."""
    q = registry().Quantity
    return float(
        (q(AIR_DENSITY) * q(AIR_SPECIFIC_HEAT) * q(1.0, "m**3/s") * q(1.0, "K") * q(STEP_MINUTES, "min"))
        .to("kWh")
        .magnitude
    )


def import_trends(
    files: Sequence,
    point_map,
    model,
    config: ImportConfig,
    *,
    names: Sequence[str] | None = None,
    map_name: str | None = None,
) -> ImportResult:
    """Import a BMS trend export for ``model`` (a :class:`bsel.sim.model.BuildingModel`).

    Parameters
    ----------
    files : the export's CSV files (paths, or bytes / buffers named by ``names``), any of the three layouts.
    point_map : a :class:`PointMap`, or its CSV (path, bytes or buffer; ``map_name`` names bytes).
    config : time zone, gap and meter limits, carriers stated absent.

    Raises
    ------
    TrendImportError
        Naming file, line and field: a malformed export or map (:func:`read_trends`, :func:`read_point_map`), a
        point of the export not in the map or a mapped point in no file, an export unit that contradicts the
        map, a required role without a point, a cumulative meter going down, no complete step at all.
    """
    series = read_trends(files, config.timezone, names=names)
    pmap = point_map if isinstance(point_map, PointMap) else read_point_map(point_map, model, name=map_name)
    _check_points(series, pmap)
    used = [p for p in pmap.points if p.role != IGNORE]
    # the steps every point could cover: from the latest first sample to the earliest last one
    first = max(series[p.point].times[0] for p in used)
    last = min(series[p.point].times[-1] for p in used)
    start = pd.Timestamp(first).ceil(f"{STEP_MINUTES}min").to_datetime64()
    stop = pd.Timestamp(last).floor(f"{STEP_MINUTES}min").to_datetime64()
    grid = np.arange(start, stop + _STEP, _STEP).astype("datetime64[ns]")
    if len(grid) < 1:
        raise TrendImportError(
            [
                LogIssue(
                    ", ".join(sorted({str(series[p.point].files[0]) for p in used})),
                    None,
                    None,
                    "the export covers no whole 15-minute step",
                )
            ]
        )
    steps, gaps = _resample_all(series, used, grid, config)
    derived, left_out, absent = _derive(model, pmap, steps, grid, config)
    return _assemble(model, pmap, series, derived, left_out, absent, gaps, grid, config)


def _check_points(series: dict[str, PointSeries], pmap: PointMap) -> None:
    issues: list[LogIssue] = []
    mapped = pmap.by_point()
    for s in series.values():
        if s.point not in mapped:
            f, _ = s.where(0)
            issues.append(
                LogIssue(
                    f,
                    1,
                    s.point,
                    f"point '{s.point}' is not in the point map {pmap.source} (map it, or give it the role 'ignore')",
                )
            )
    for p in pmap.points:
        s = series.get(p.point)
        if s is None:
            issues.append(LogIssue(pmap.source, p.line, "point", f"point '{p.point}' is in none of the export files"))
        elif s.unit and p.role != IGNORE:
            try:
                same = parse_unit(s.unit) == parse_unit(p.unit)
            except UnitError as exc:
                same, why = False, str(exc)
            else:
                why = f"the point map says '{p.unit}'"
            if not same:
                f, line = s.where(0)
                issues.append(LogIssue(f, line, "unit", f"point '{p.point}' is exported in '{s.unit}' but {why}"))
    if issues:
        raise TrendImportError(issues)


def _resample_all(series, used: list[MappedPoint], grid, config) -> tuple[dict[str, StepValues], list[GapRecord]]:
    max_steps = int(config.max_fill_minutes // STEP_MINUTES)
    meter_limit = np.timedelta64(int(config.max_meter_interval_hours * 3600), "s")
    issues: list[LogIssue] = []
    steps: dict[str, StepValues] = {}
    gaps: list[GapRecord] = []
    for p in used:
        s = series[p.point]
        role = ROLE_BY_NAME[p.role]
        rule, target = role.resample, role.unit
        if role.resample == "meter":
            try:
                values = convert(s.values, p.unit, "kWh", "an energy")
            except UnitError:
                values, rule, target = convert(s.values, p.unit, "kW", "a power"), "integrate", "kW"
            else:
                if p.series == "cumulative":
                    for j in np.flatnonzero(np.diff(values) < 0)[:5]:
                        f, line = s.where(j + 1)
                        issues.append(
                            LogIssue(
                                f,
                                line,
                                p.point,
                                f"the cumulative meter reading falls ({s.values[j]:g} -> {s.values[j + 1]:g} {p.unit}): "  # noqa: E501
                                "a reset or rollover; split the export there",
                            )
                        )
        else:
            values = convert(s.values, p.unit, target, f"{role.what} (role {role.name})")
        sv = to_steps(s.times, values, rule, p.series, grid, max_meter_interval=meter_limit)
        for a, b, filled in fill_gaps(sv, max_steps, rule):
            if not filled and (a == 0 or b == len(grid) - 1):
                continue  # before the point's first or after its last sample: outside the logs, not a gap
            gaps.append(
                GapRecord(
                    p.point,
                    f"{pd.Timestamp(grid[a]):%Y-%m-%d %H:%M}",
                    f"{pd.Timestamp(grid[b]) + pd.Timedelta(minutes=STEP_MINUTES):%Y-%m-%d %H:%M}",
                    b - a + 1,
                    "filled (linear)"
                    if filled and rule != "last"
                    else "filled (held)"
                    if filled
                    else "not filled: logs split",
                )
            )
        steps[p.point] = sv
    if issues:
        raise TrendImportError(issues)
    return steps, gaps


@dataclass
class _Column:
    values: np.ndarray  # [K, Z]
    rule: str
    points: dict[str, list[str]]
    filled: np.ndarray  # [K, Z] bool
    spread: np.ndarray  # [K, Z] bool


def _derive(
    model, pmap: PointMap, steps: dict[str, StepValues], grid, config
) -> tuple[dict[str, _Column], dict[str, str], dict[str, str]]:
    """The log columns ``[K, Z]`` of every model zone, the zones left out of the logs (zone -> why) and the
    optional columns not written (column -> why)."""
    zones = model.zone_names
    n, nz = len(grid), len(zones)
    issues: list[LogIssue] = []

    def need(role: str, target: str, column: str) -> MappedPoint | None:
        p = pmap.find(role, target)
        if p is None:
            issues.append(
                LogIssue(
                    pmap.source,
                    None,
                    "role",
                    f"no point of role '{role}' for {_label(role, target)}: {column} needs it",
                )
            )
        return p

    def get(p: MappedPoint | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if p is None:
            return np.full(n, np.nan), np.zeros(n, bool), np.zeros(n, bool)
        sv = steps[p.point]
        return sv.values, sv.filled, sv.spread

    cols: dict[str, _Column] = {}

    def put(name, rule, per_zone):  # per_zone: list of (values, filled, spread, {target: [points]})
        pts: dict[str, list[str]] = {}
        for *_rest, used in per_zone:
            for k, v in used.items():
                pts.setdefault(k, [])
                pts[k] += [x for x in v if x not in pts[k]]
        cols[name] = _Column(
            np.stack([v for v, *_ in per_zone], axis=1),
            rule,
            pts,
            np.stack([f for _, f, *_ in per_zone], axis=1),
            np.stack([s for _, _, s, _ in per_zone], axis=1),
        )

    building = {r: pmap.find(r, "") for r in ("outdoor_temp", "solar")}
    for role, column, rule in (
        ("outdoor_temp", "outdoor_temp_c", "mean of the samples in each step, in degC"),
        ("solar", "direct_solar_w_m2", "mean of the samples in each step, in W/m2, negatives set to 0"),
    ):
        p = building[role] or need(role, "", column)
        v, f, s = get(p)
        v = np.maximum(v, 0.0) if role == "solar" else v
        put(column, rule, [(v, f, s, {"building": [p.point] if p else []})] * nz)
    per: dict[str, list] = {
        c: [] for c in ("zone_temp_c", "zone_rh_pct", "occupied", "action", "reheat_kwh", "cooling_kwh", "hvac_on")
    }
    opt: dict[str, list] = {c: [] for c in ("fan_kwh", "heating_setpoint_c", "cooling_setpoint_c")}
    airflow: list[np.ndarray | None] = []
    rules: dict[str, str] = {}
    factor = _reheat_factor()
    scheduled: tuple[np.ndarray, dict[str, list[str]]] | None = None
    from_model: list[str] = []
    left_out: dict[str, str] = {}  # zone -> why it is not in the logs
    unplaced: list[LogIssue] = []  # why, as issues: raised only when no zone is left
    for zi_idx, zi in enumerate(model.zones):
        z, loop = zi.name, zi.air_loop
        for role, column, rule in (
            ("zone_temp", "zone_temp_c", "mean of the samples in each step, in degC"),
            ("zone_rh", "zone_rh_pct", "mean of the samples in each step, in %"),
        ):
            p = need(role, z, column)
            per[column].append((*get(p), {z: [p.point] if p else []}))
            rules[column] = rule
        p = pmap.find("occupancy", z)
        if p is None:
            if scheduled is None:
                scheduled = _scheduled_occupancy(model, grid, issues)
            per["occupied"].append((scheduled[0][:, zi_idx], np.zeros(n, bool), np.zeros(n, bool), {}))
            from_model.append(z)
        else:
            v, f, s = get(p)
            per["occupied"].append((np.where(np.isnan(v), np.nan, (v >= 0.5).astype(float)), f, s, {z: [p.point]}))
        fan_s, fan_p = pmap.find("fan_status", loop), pmap.find("fan_power", loop)
        if fan_s is not None:
            v, f, s = get(fan_s)
            on = np.where(np.isnan(v), np.nan, (v >= 0.5).astype(float))
            rules["hvac_on"] = "fan_status of the zone's air loop (last sample in the step) >= 0.5"
            on_pts = {loop: [fan_s.point]}
        elif fan_p is not None:
            v, f, s = get(fan_p)
            on = np.where(np.isnan(v), np.nan, (v > 0).astype(float))
            rules["hvac_on"] = "fan energy of the zone's air loop in the step > 0"
            on_pts = {loop: [fan_p.point]}
        else:
            need("fan_status", loop, "hvac_on")
            on, f, s, on_pts = np.full(n, np.nan), np.zeros(n, bool), np.zeros(n, bool), {}
        per["hvac_on"].append((on, f, s, on_pts))
        sp, fr = pmap.find("min_flow_setpoint", z), pmap.find("min_flow_fraction", z)
        if sp is not None:
            v, fa, sa = get(sp)
            frac = v / sp.design_max_m3s
            rules["action"] = (
                "min_flow_setpoint / design_max of the box (last sample in the step), clipped to 0-1, "
                "0 while hvac_on is 0"
            )
            used = {z: [sp.point]}
        elif fr is not None:
            frac, fa, sa = get(fr)
            rules["action"] = "min_flow_fraction (last sample in the step), clipped to 0-1, 0 while hvac_on is 0"
            used = {z: [fr.point]}
        else:
            need("min_flow_setpoint", z, "action")
            frac, fa, sa, used = np.full(n, np.nan), np.zeros(n, bool), np.zeros(n, bool), {}
        act = np.where(on == 1.0, np.clip(frac, 0.0, 1.0), np.where(np.isnan(on), np.nan, 0.0))
        per["action"].append((act, fa | f, sa | s, {**used, **on_pts}))
        flow_p = pmap.find("airflow", z)
        airflow.append(get(flow_p)[0] if flow_p is not None else None)
        rp = pmap.find("reheat_power", z)
        if rp is not None:
            per["reheat_kwh"].append((*get(rp), {z: [rp.point]}))
            rules["reheat_kwh"] = "integral of the reheat power over the step, in kWh"
        else:
            da, sat = pmap.find("discharge_temp", z), pmap.find("supply_temp", loop)
            lacking = [
                (r, t)
                for r, t, q in (("airflow", z, flow_p), ("discharge_temp", z, da), ("supply_temp", loop, sat))
                if q is None
            ]
            if lacking:
                # the zone's reheat cannot be derived: it is left out of the logs (reheat_kwh is a required
                # column), stated in the report; the others are imported
                names = " and no ".join(r if r != "supply_temp" else f"{r} (air loop {t})" for r, t in lacking)
                left_out[z] = (
                    f"left out of the logs: no {names} point, so its reheat_kwh cannot be derived "
                    "(a reheat_power point would serve)"
                )
                unplaced.extend(
                    LogIssue(
                        pmap.source, None, "role", f"no point of role '{r}' for {_label(r, t)}: reheat_kwh needs it"
                    )
                    for r, t in lacking
                )
                per["reheat_kwh"].append((np.full(n, np.nan), np.zeros(n, bool), np.zeros(n, bool), {}))
            else:
                vv, vf, vs = get(flow_p)
                dv, df, ds = get(da)
                sv_, sf, ss = get(sat)
                q = np.maximum(factor * vv * (dv - sv_), 0.0)
                per["reheat_kwh"].append(
                    (q, vf | df | sf, vs | ds | ss, {z: [flow_p.point, da.point], loop: [sat.point]})
                )
                rules["reheat_kwh"] = (
                    f"max(0, rho*cp*airflow*(discharge_temp - supply_temp of the air loop)) * {STEP_MINUTES} min, "
                    f"rho = {AIR_DENSITY}, cp = {AIR_SPECIFIC_HEAT}, on the step means"
                )
        cp_ = need("cooling_power", loop, "cooling_kwh")
        per["cooling_kwh"].append((*get(cp_), {loop: [cp_.point] if cp_ else []}))
        rules["cooling_kwh"] = (
            "integral of the air loop's cooling coil power over the step, in kWh (the same for every zone of the loop)"
        )
        for role, column, rule, target in (
            ("fan_power", "fan_kwh", "integral of the air loop's fan power over the step, in kWh", loop),
            ("heating_setpoint", "heating_setpoint_c", "last sample in each step, in degC", z),
            ("cooling_setpoint", "cooling_setpoint_c", "last sample in each step, in degC", z),
        ):
            p = pmap.find(role, target)
            opt[column].append((*get(p), {target: [p.point]}) if p else None)
            rules[column] = rule
    if len(left_out) == nz:
        issues.extend(unplaced)
    if issues:
        raise TrendImportError(issues)
    rules["occupied"] = _occupancy_rule(from_model, scheduled[1] if scheduled else {}, nz)
    for column, per_zone in per.items():
        put(column, rules[column], per_zone)
    for column, per_zone in opt.items():
        if all(x is not None for x in per_zone):
            put(column, rules[column], per_zone)
    absent = _shares(model, pmap, steps, cols, airflow, left_out, config, put)
    return cols, left_out, absent


def _scheduled_occupancy(model, grid, issues: list[LogIssue]) -> tuple[np.ndarray, dict[str, list[str]]]:
    """``occupied [K, Z]`` and the People schedules per zone from the model (:mod:`bsel.sim.schedules`)."""
    try:
        occ = zone_occupancy(model, pd.DatetimeIndex(grid))
    except ModelError as exc:
        issues.append(LogIssue(model.source.name, None, "People", f"no occupancy point and {exc}"))
        return np.full((len(grid), len(model.zone_names)), np.nan), {}
    return occ.occupied, occ.schedules


def _occupancy_rule(from_model: list[str], schedules: dict[str, list[str]], n_zones: int) -> str:
    point_rule = "last sample in each step >= 0.5"
    if not from_model:
        return point_rule
    names = sorted({s for z in from_model for s in schedules.get(z, [])})
    none = [z for z in from_model if not schedules.get(z)]
    rule = (
        "from the model's schedules: 1 where a People object of the zone has a number-of-people schedule above 0 "
        "at the step's start (weekdays and holidays of the real calendar, standard time)"
        + (f"; schedules {', '.join(names)}" if names else "")
        + (f"; no People in {', '.join(none)}: 0" if none else "")
    )
    if len(from_model) == n_zones:
        return rule
    return f"occupancy point ({point_rule}) where mapped; {rule} for {', '.join(from_model)}"


def _shares(model, pmap, steps, cols, airflow, left_out, config, put) -> dict[str, str]:
    """The ``zone_<carrier>_kwh`` columns from the building's HVAC meters, by the split of bsel.sim.attribution;
    a coarse meter of a heating carrier is first spread by the heating proxy (:mod:`bsel.logs.meters`). Returns
    ``column -> why`` for each carrier column not written."""
    groups = list(CARRIER_GROUPS)
    meters = {g: pmap.find(f"meter_{g}", "") for g in groups}
    n, nz = cols["reheat_kwh"].values.shape
    none = (np.zeros(n), np.zeros(n, bool), np.zeros(n, bool), {})
    no_air = [z.name for z, a in zip(model.zones, airflow, strict=True) if a is None]
    group_of = [groups.index(CARRIER_BY_KEY[z.reheat_carrier].group) if z.reheat_carrier else None for z in model.zones]
    reheat = cols["reheat_kwh"].values
    proxy = heating_proxy(cols["outdoor_temp_c"].values[:, 0], cols["hvac_on"].values)
    why: dict[str, str] = {}
    building = np.zeros((n, len(groups)))
    split: list[tuple[int, MappedPoint, StepValues, str]] = []
    for gi, g in enumerate(groups):
        column, p = group_column(g), meters[g]
        if p is None:
            if g in config.absent_carriers:
                put(column, f"0: stated absent ({g} in ImportConfig.absent_carriers)", [none] * nz)
            else:
                why[column] = f"no meter_{g} point (and {g} not stated absent in ImportConfig.absent_carriers)"
            continue
        if no_air:
            why[column] = f"no airflow point for {', '.join(no_air)}: the {g} meter cannot be split over the zones"
            continue
        unknown = [z.name for z, k in zip(model.zones, group_of, strict=True) if k == gi and z.name in left_out]
        if unknown:
            why[column] = (
                f"the {g} reheat of {', '.join(unknown)} (left out of the logs) is unknown: the {g} meter cannot be "
                "split over the zones"
            )
            continue
        sv = steps[p.point]
        spread_text = ""
        if sv.spread.any():
            if config.meter_spread == "heating" and g in HEATING_CARRIERS:
                spread_by_weights(sv, proxy, STEP_MINUTES / 60)
            spread_text = "; " + spread_rule_text(config.meter_spread, g)
        building[:, gi] = sv.values
        split.append((gi, p, sv, spread_text))
    if not split:
        return why
    air = np.stack(airflow, axis=1)
    areas = np.array([z.floor_area_m2 for z in model.zones])
    zero = np.zeros((n, len(groups)))
    zone, _own = split_zone_energy(
        np.nan_to_num(building), zero, np.nan_to_num(reheat), group_of, zero, np.zeros(n), np.nan_to_num(air), areas
    )
    for gi, p, sv, spread_text in split:
        g = groups[gi]
        own = [k for k, grp in enumerate(group_of) if grp == gi]
        bad = np.isnan(building[:, gi]) | np.isnan(air).any(axis=1) | np.isnan(reheat[:, own]).any(axis=1)
        v = np.where(bad[:, None], np.nan, zone[:, :, gi])
        rule = (
            f"the building's {g} meter ({'power integrated' if _is_power(p.unit) else 'energy'} per step) "
            "split over the zones: own electric/fuel reheat, the rest by the boxes' air flow (floor area when no flow)"
            + spread_text
        )
        put(group_column(g), rule, [(v[:, k], sv.filled, sv.spread, {"building": [p.point]}) for k in range(nz)])
    return why


def _is_power(unit: str) -> bool:
    try:
        convert([1.0], unit, "kW", "a power")
        return True
    except UnitError:
        return False


def _label(role: str, target: str) -> str:
    scope = ROLE_BY_NAME[role].scope if role in ROLE_BY_NAME else "building"
    return {"zone": f"zone '{target}'", "loop": f"air loop '{target}'"}.get(scope, "the building")


def _assemble(
    model, pmap, series, cols: dict[str, _Column], left_out: dict[str, str], why: dict[str, str], gaps, grid, config
) -> ImportResult:
    keep = [k for k, z in enumerate(model.zone_names) if z not in left_out]
    zones = [model.zone_names[k] for k in keep]
    cols = {
        c: _Column(v.values[:, keep], v.rule, v.points, v.filled[:, keep], v.spread[:, keep]) for c, v in cols.items()
    }
    n, nz = len(grid), len(zones)
    order = [
        c
        for c in (
            "outdoor_temp_c",
            "direct_solar_w_m2",
            "zone_rh_pct",
            "zone_temp_c",
            "occupied",
            "action",
            "reheat_kwh",
            "cooling_kwh",
            "hvac_on",
            "fan_kwh",
            "heating_setpoint_c",
            "cooling_setpoint_c",
            *(group_column(g) for g in CARRIER_GROUPS),
        )
        if c in cols
    ]
    complete = np.ones(n, bool)
    for c in order:
        complete &= np.isfinite(cols[c].values).all(axis=1)
    stamps = pd.DatetimeIndex(grid)
    flags_filled = np.full((n, nz), "", dtype=object)
    flags_spread = np.full((n, nz), "", dtype=object)
    for c in order:
        for mask, flags in ((cols[c].filled, flags_filled), (cols[c].spread, flags_spread)):
            flags[mask] = flags[mask] + np.where(flags[mask] == "", "", ";") + c
    edges = np.flatnonzero(np.diff(np.concatenate([[0], complete.astype(np.int8), [0]])))
    logs: list[LogTable] = []
    segments: list[tuple[str, str, int]] = []
    files = sorted({str(f) for s in series.values() for f in set(s.files)})
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        frame = pd.DataFrame(
            {
                "timestamp": np.repeat(stamps[a:b].strftime("%Y-%m-%d %H:%M").to_numpy(), nz),
                "zone": np.tile(np.array(zones, dtype=object), b - a),
            }
        )
        frame.insert(2, "outdoor_temp_c", cols["outdoor_temp_c"].values[a:b].ravel())
        frame.insert(3, "direct_solar_w_m2", cols["direct_solar_w_m2"].values[a:b].ravel())
        frame.insert(4, "hour", np.repeat(stamps[a:b].hour.to_numpy(), nz))
        for c in order[2:]:
            v = cols[c].values[a:b].ravel()
            frame[c] = v.astype(np.int64) if c in ("occupied", "hvac_on") else v
        frame["x_filled"] = flags_filled[a:b].ravel()
        frame["x_spread"] = flags_spread[a:b].ravel()
        logs.append(LogTable.from_frame(frame, source=f"{', '.join(files)} (imported)", zones=zones))
        segments.append((f"{stamps[a]:%Y-%m-%d %H:%M}", f"{stamps[b - 1]:%Y-%m-%d %H:%M}", int(b - a)))
    if not logs:
        raise TrendImportError(
            [
                LogIssue(
                    ", ".join(files),
                    None,
                    None,
                    "no 15-minute step has every required column: see the gaps of the points",
                )
            ]
        )
    columns = [
        ColumnProvenance(
            c, cols[c].rule, cols[c].points, int(cols[c].filled[complete].sum()), int(cols[c].spread[complete].sum())
        )
        for c in order
    ]
    columns.insert(2, ColumnProvenance("hour", "hour of the step's standard-time timestamp"))
    absent = {}
    for c in ("fan_kwh", "heating_setpoint_c", "cooling_setpoint_c"):
        if c not in cols:
            absent[c] = "no point of its role for every zone / air loop"
    absent.update(why)
    model_only = _model_only(zones, left_out, absent)
    year = int(pd.Timestamp(grid[0]).year)
    offset = standard_offset(ZoneInfo(config.timezone), year).total_seconds() / 3600
    report = ImportReport(
        files=files,
        point_map=pmap.source,
        timezone=config.timezone,
        standard_offset_h=offset,
        segments=segments,
        columns=columns,
        absent=absent,
        gaps=gaps,
        ignored_points=[p.point for p in pmap.points if p.role == IGNORE],
        model_only_zones=model_only,
    )
    return ImportResult(logs, report)


def _model_only(zones: list[str], left_out: dict[str, str], absent: dict[str, str]) -> dict[str, str]:
    """Zone -> why its credit under the whole-building objectives (``site``, ``source``, ``cost``, ``carbon``)
    cannot be computed from the imported points: the zones left out of the logs, and every logged zone when a
    carrier's share or the comfort term's setpoints are not written (``docs/IMPORT.md``)."""
    needed = (*(group_column(g) for g in CARRIER_GROUPS), "heating_setpoint_c", "cooling_setpoint_c")
    reasons = [f"{c} not written ({absent[c]})" for c in needed if c in absent]
    out = {z: "; ".join(reasons) for z in zones} if reasons else {}
    return {**out, **left_out}
