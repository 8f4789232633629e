"""Run KPIs (method.md section 8, BOPTEST-style definitions).

Energy: HVAC electricity and HVAC gas from EnergyPlus's ``Electricity:HVAC`` and ``NaturalGas:HVAC`` meters
(kWh), their sum, each also per m2 of the VAV zones' floor area. Thermal discomfort per zone: the integral over
occupied time of the distance of the zone temperature below the heating setpoint or above the cooling setpoint
(K*h); the run figure is the mean over zones. ``hours_outside_1k``: hours in which any occupied zone is more than
1 K outside its setpoints.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd


@dataclass(frozen=True)
class RunKPIs:
    """KPIs of one simulated run; energies in kWh, areas in m2, discomfort in K*h, times in hours/seconds."""

    hvac_electricity_kwh: float
    gas_kwh: float
    total_kwh: float
    hvac_electricity_kwh_m2: float
    gas_kwh_m2: float
    total_kwh_m2: float
    discomfort_kh: float
    hours_outside_1k: float
    reheat_kwh: float
    cooling_kwh: float
    fan_kwh: float
    floor_area_m2: float
    sim_seconds: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def zone_discomfort(records: pd.DataFrame, step_hours: float) -> pd.Series:
    """Per-step discomfort (K*h) of each record: occupied distance outside [heating, cooling] setpoints."""
    temp = records["zone_temp_c"].to_numpy()
    below = np.maximum(records["heating_setpoint_c"].to_numpy() - temp, 0.0)
    above = np.maximum(temp - records["cooling_setpoint_c"].to_numpy(), 0.0)
    occupied = records["occupied"].to_numpy() > 0
    return pd.Series((below + above) * occupied * step_hours, index=records.index)


def compute_kpis(
    records: pd.DataFrame,
    *,
    floor_area_m2: float,
    hvac_electricity_kwh: float,
    gas_kwh: float,
    loop_cooling_kwh: float,
    loop_fan_kwh: float,
    step_hours: float,
    sim_seconds: float,
) -> tuple[RunKPIs, pd.DataFrame]:
    """KPIs of a run from its per-step records (log format with setpoints) and meter totals.

    Returns the run KPIs and a per-zone frame ``[zone, reheat_kwh, cooling_kwh, discomfort_kh,
    hours_outside_1k, mean_action]`` (cooling is that of the zone's air loop; ``mean_action`` over HVAC-on steps).
    """
    frame = records.assign(discomfort_kh=zone_discomfort(records, step_hours))
    temp = frame["zone_temp_c"]
    outside = ((frame["heating_setpoint_c"] - temp > 1.0) | (temp - frame["cooling_setpoint_c"] > 1.0)) & (
        frame["occupied"] > 0
    )
    frame["outside_1k_h"] = outside.astype(float) * step_hours
    frame["on_action"] = frame["action"].where(frame["hvac_on"] > 0)
    per_zone = (
        frame.groupby("zone", sort=False)
        .agg(
            reheat_kwh=("reheat_kwh", "sum"),
            cooling_kwh=("cooling_kwh", "sum"),
            discomfort_kh=("discomfort_kh", "sum"),
            hours_outside_1k=("outside_1k_h", "sum"),
            mean_action=("on_action", "mean"),
        )
        .reset_index()
    )
    any_outside = outside.groupby(frame["timestamp"]).any()
    area = max(floor_area_m2, 1e-9)
    total = hvac_electricity_kwh + gas_kwh
    kpis = RunKPIs(
        hvac_electricity_kwh=hvac_electricity_kwh,
        gas_kwh=gas_kwh,
        total_kwh=total,
        hvac_electricity_kwh_m2=hvac_electricity_kwh / area,
        gas_kwh_m2=gas_kwh / area,
        total_kwh_m2=total / area,
        discomfort_kh=float(per_zone["discomfort_kh"].mean()) if len(per_zone) else 0.0,
        hours_outside_1k=float(any_outside.sum() * step_hours),
        reheat_kwh=float(per_zone["reheat_kwh"].sum()),
        cooling_kwh=loop_cooling_kwh,
        fan_kwh=loop_fan_kwh,
        floor_area_m2=floor_area_m2,
        sim_seconds=sim_seconds,
    )
    return kpis, per_zone
