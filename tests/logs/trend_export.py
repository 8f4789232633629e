"""Writing a simulated run as a BMS trend export, the way a BMS would trend it, to test the import against.

From the runner's 15-minute records (standard time, SI) it writes 5-minute samples held from each step (every
step's value at its start, +5 and +10 minutes; a power is the step's energy / 15 min, so the held staircase
integrates back to it exactly), in US units (degF, CFM, kBtu/h, Btu/h/ft2, kWh and kBtu meters) and local time of
America/Los_Angeles with its daylight-saving shift, in the wide, long or one-file-per-point layout.

The simulation logs no discharge temperature: the export writes the one the reheat energy implies at the box's
air flow (``T_discharge = T_supply + reheat / (rho * cp * V * 15 min)``, the inverse of the importer's formula),
with the box's flow from the zone's supply-air mass flow over standard air density and a constant 55 degF supply
temperature. The box's design maximum flow is a stated 1000 CFM for every zone (the action is setpoint / 1000 CFM).
"""

from __future__ import annotations

import csv
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np
import pandas as pd

from bsel.energy import CARRIER_GROUPS, group_column
from bsel.logs.importer import AIR_DENSITY, _reheat_factor
from bsel.logs.trends import standard_offset
from bsel.logs.units import convert, registry

TZ = "America/Los_Angeles"
DESIGN_MAX_CFM = 1000.0
SUPPLY_F = 55.0
SAMPLE_MIN = 5


def _points(records: pd.DataFrame, model) -> list[tuple[str, str, str, str, str, np.ndarray, str, str]]:
    """(point, role, target, unit, series, values [K] per step, design_max, kind) of every point; ``kind``:
    ``held`` (a state or power: held over the step), ``meter`` (a cumulative reading at each step start)."""
    zones = model.zone_names
    by = {z: records[records["zone"] == z].reset_index(drop=True) for z in zones}
    first = by[zones[0]]
    out = []
    rho = registry().Quantity(AIR_DENSITY).to("kg/m**3").magnitude
    out.append(
        ("OAT", "outdoor_temp", "", "degF", "", convert(first["outdoor_temp_c"], "degC", "degF", ""), "", "held")
    )
    sol = convert(first["direct_solar_w_m2"], "W/m**2", "Btu/h/ft**2", "")
    out.append(("WX/SOLAR", "solar", "", "BTU/hr/ft2", "", sol, "", "held"))
    for g in CARRIER_GROUPS:
        total = sum(by[z][group_column(g)].to_numpy() for z in zones)
        if g == "electricity":
            out.append(("MAIN/ELEC-KWH", "meter_electricity", "", "kWh", "cumulative", total, "", "meter"))
        elif g == "natural_gas":
            out.append(
                (
                    "MAIN/GAS-KBTU",
                    "meter_natural_gas",
                    "",
                    "kBtu",
                    "cumulative",
                    convert(total, "kWh", "kBtu", ""),
                    "",
                    "meter",
                )
            )
    for loop, info in model.air_loops.items():
        z0 = by[info.zones[0]]
        out.append((f"{loop}/SA-T", "supply_temp", loop, "degF", "", np.full(len(z0), SUPPLY_F), "", "held"))
        out.append((f"{loop}/SF-S", "fan_status", loop, "-", "", z0["hvac_on"].to_numpy(float), "", "held"))
        out.append((f"{loop}/SF-KW", "fan_power", loop, "kW", "", z0["fan_kwh"].to_numpy() / 0.25, "", "held"))
        clg = convert(z0["cooling_kwh"].to_numpy() / 0.25, "kW", "kBtu/h", "")
        out.append((f"{loop}/CLG-KBTUH", "cooling_power", loop, "kBtu/hr", "", clg, "", "held"))
    factor = _reheat_factor()
    for zi in model.zones:
        z, loop, d = zi.name, zi.air_loop, by[zi.name]
        p = f"{loop}/{z}"
        v_m3s = d["supply_air_kg_s"].to_numpy() / rho
        ts_c = convert(np.full(len(d), SUPPLY_F), "degF", "degC", "")
        with np.errstate(divide="ignore", invalid="ignore"):
            rise = np.where(v_m3s > 0, d["reheat_kwh"].to_numpy() / (factor * v_m3s), 0.0)
        out += [
            (f"{p}/ZN-T", "zone_temp", z, "degF", "", convert(d["zone_temp_c"], "degC", "degF", ""), "", "held"),
            (f"{p}/ZN-RH", "zone_rh", z, "%RH", "", d["zone_rh_pct"].to_numpy(), "", "held"),
            (f"{p}/OCC", "occupancy", z, "-", "", d["occupied"].to_numpy(float), "", "held"),
            (
                f"{p}/HTG-SP",
                "heating_setpoint",
                z,
                "degF",
                "",
                convert(d["heating_setpoint_c"], "degC", "degF", ""),
                "",
                "held",
            ),
            (
                f"{p}/CLG-SP",
                "cooling_setpoint",
                z,
                "degF",
                "",
                convert(d["cooling_setpoint_c"], "degC", "degF", ""),
                "",
                "held",
            ),
            (
                f"{p}/FLOW-MIN-SP",
                "min_flow_setpoint",
                z,
                "CFM",
                "",
                d["action"].to_numpy() * DESIGN_MAX_CFM,
                f"{DESIGN_MAX_CFM:g}",
                "held",
            ),
            (f"{p}/FLOW", "airflow", z, "CFM", "", convert(v_m3s, "m**3/s", "ft**3/min", ""), "", "held"),
            (f"{p}/DA-T", "discharge_temp", z, "degF", "", convert(ts_c + rise, "degC", "degF", ""), "", "held"),
        ]
    return out


def _samples(values: np.ndarray, kind: str, n: int) -> np.ndarray:
    """5-minute samples of per-step values: held, or a cumulative meter read every 5 minutes (one reading more)."""
    per = 15 // SAMPLE_MIN
    if kind == "held":
        return np.repeat(values, per)
    cum = np.concatenate([[0.0], np.cumsum(values)]) + 1000.0
    fine = np.arange(n * per + 1) / per
    return np.interp(fine, np.arange(n + 1), cum)


def _local(stamps: pd.DatetimeIndex, offsets: bool) -> list[str]:
    std = pd.Timedelta(standard_offset(ZoneInfo(TZ), int(stamps[0].year)))
    local = (stamps - std).tz_localize("UTC").tz_convert(TZ)
    if offsets:
        return [t.isoformat(timespec="minutes") for t in local]
    return list(local.strftime("%Y-%m-%d %H:%M"))


def export_trends(records: pd.DataFrame, model, layout: str, out_dir: Path) -> tuple[list[Path], Path]:
    """Write ``records`` as a trend export in ``layout`` (``wide``, ``long``, ``per_point``) and its point map;
    returns the export files and the map. The long layout writes UTC offsets, the others local time without."""
    out_dir.mkdir(parents=True, exist_ok=True)
    stamps = pd.DatetimeIndex(pd.to_datetime(records["timestamp"].unique()))
    n = len(stamps)
    fine = pd.date_range(stamps[0], periods=n * 3 + 1, freq=f"{SAMPLE_MIN}min")
    points = _points(records, model)
    times = _local(fine, offsets=layout == "long")
    files: list[Path] = []
    cols = {}
    for point, _role, _t, unit, _s, values, _d, kind in points:
        s = _samples(np.asarray(values, dtype=float), kind, n)
        cols[point] = (s, unit, len(s))
    if layout == "wide":
        path = out_dir / "trends.csv"
        with path.open("w", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(["Timestamp", *cols])
            for i, t in enumerate(times):
                w.writerow([t, *(repr(float(v[0][i])) if i < v[2] else "" for v in cols.values())])
        files.append(path)
    elif layout == "long":
        path = out_dir / "trends_long.csv"
        with path.open("w", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(["point", "timestamp", "value", "unit"])
            for point, (s, unit, m) in cols.items():
                for i in range(m):
                    w.writerow([point, times[i], repr(float(s[i])), unit])
        files.append(path)
    else:
        for k, (point, (s, _unit, m)) in enumerate(cols.items()):
            path = out_dir / f"p{k:03d}.csv"
            with path.open("w", newline="") as fh:
                w = csv.writer(fh, lineterminator="\n")
                w.writerow(["timestamp", point])
                for i in range(m):
                    w.writerow([times[i], "on" if s[i] == 1.0 and point.endswith("/OCC") else repr(float(s[i]))])
            files.append(path)
    pmap = out_dir / "points.csv"
    with pmap.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["point", "role", "zone", "unit", "series", "design_max", "design_max_unit"])
        for point, role, target, unit, series, _v, design, _k in points:
            w.writerow([point, role, target, unit, series, design, "CFM" if design else ""])
    return files, pmap
