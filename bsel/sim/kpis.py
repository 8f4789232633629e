"""Run KPIs (BOPTEST-style definitions).

Energy is HVAC energy as EnergyPlus meters it (:mod:`bsel.energy`): the end uses Heating, Cooling, Fans, Pumps,
Heat Rejection, Humidification and Heat Recovery in every carrier, plant included, in kWh. The KPIs give it per
carrier group (electricity, natural gas, district heating, district cooling, other fuels; they add up to
``total_kwh``) and per end use (they add up to ``total_kwh`` too), each carrier also per m2 of the VAV zones'
floor area. ``reheat_kwh`` is the zones' VAV reheat coil energy (consumption for electric coils, heat delivered
for hot-water coils: it is part of Heating, not an addition to it).

Thermal discomfort per zone: the integral over occupied time of the distance of the zone temperature below the
heating setpoint or above the cooling setpoint (K*h); the run figure ``discomfort_kh`` is the mean over zones,
``discomfort_total_kh`` the sum. ``hours_outside_1k``: hours in which any occupied zone is more than 1 K outside
its setpoints.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from bsel.comfort import zone_discomfort
from bsel.energy import END_USE_KPI, GROUP_KPI
from bsel.sim.ventilation import SHORTFALL_SLACK, shortfall

#: KPI names of the energy per carrier group, in :data:`bsel.energy.CARRIER_GROUPS` order; they add up to total.
CARRIER_KPIS: tuple[str, ...] = tuple(GROUP_KPI.values())
#: KPI names of the energy per end use, in :data:`bsel.energy.END_USES` order; they add up to total.
END_USE_KPIS: tuple[str, ...] = tuple(END_USE_KPI.values())


@dataclass(frozen=True)
class RunKPIs:
    """KPIs of one simulated run; energies in kWh, areas in m2, discomfort in K*h, times in hours/seconds."""

    hvac_electricity_kwh: float
    gas_kwh: float
    district_heating_kwh: float
    district_cooling_kwh: float
    other_fuels_kwh: float
    total_kwh: float
    hvac_electricity_kwh_m2: float
    gas_kwh_m2: float
    total_kwh_m2: float
    heating_kwh: float
    cooling_kwh: float
    fan_kwh: float
    pumps_kwh: float
    heat_rejection_kwh: float
    humidification_kwh: float
    heat_recovery_kwh: float
    reheat_kwh: float
    discomfort_kh: float
    discomfort_total_kh: float
    hours_outside_1k: float
    floor_area_m2: float
    sim_seconds: float
    #: occupied zone-hours in which a zone got less outdoor air than it requires (summed over zones; NaN when no
    #: zone states a requirement) and the worst shortfall ``1 - delivered / required`` (:mod:`bsel.sim.ventilation`)
    ventilation_short_h: float = float("nan")
    ventilation_worst_shortfall: float = float("nan")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def compute_kpis(
    records: pd.DataFrame,
    *,
    floor_area_m2: float,
    by_group: Mapping[str, float],
    by_end_use: Mapping[str, float],
    step_hours: float,
    sim_seconds: float,
) -> tuple[RunKPIs, pd.DataFrame]:
    """KPIs of a run from its per-step records (log format with setpoints) and metered totals.

    Parameters
    ----------
    records : the runner's per-step, per-zone records (with the ``zone_<group>_kwh`` shares).
    floor_area_m2 : floor area of the VAV zones.
    by_group : HVAC energy per carrier group (kWh; every group of :data:`bsel.energy.CARRIER_GROUPS`).
    by_end_use : HVAC energy per end use (kWh; every key of :data:`bsel.energy.END_USE_KPI`).

    Returns the run KPIs and a per-zone frame ``[zone, reheat_kwh, cooling_kwh, <group shares>, hvac_kwh,
    discomfort_kh, hours_outside_1k, mean_action]`` (``cooling_kwh``: the cooling coil energy of the zone's air
    loop; ``hvac_kwh``: the zone's share of the building's HVAC energy; ``mean_action`` over HVAC-on steps).
    """
    frame = records.assign(discomfort_kh=zone_discomfort(records, step_hours))
    temp = frame["zone_temp_c"]
    outside = ((frame["heating_setpoint_c"] - temp > 1.0) | (temp - frame["cooling_setpoint_c"] > 1.0)) & (
        frame["occupied"] > 0
    )
    frame["outside_1k_h"] = outside.astype(float) * step_hours
    frame["on_action"] = frame["action"].where(frame["hvac_on"] > 0)
    share_cols = [c for c in frame.columns if c.startswith("zone_") and c.endswith("_kwh")]
    aggs = {"reheat_kwh": ("reheat_kwh", "sum"), "cooling_kwh": ("cooling_kwh", "sum")}
    aggs.update({c: (c, "sum") for c in share_cols})
    aggs.update(
        discomfort_kh=("discomfort_kh", "sum"),
        hours_outside_1k=("outside_1k_h", "sum"),
        mean_action=("on_action", "mean"),
    )
    has_ventilation = {"outdoor_air_m3s", "outdoor_air_required_m3s"} <= set(frame.columns)
    if has_ventilation:
        # what the minimum-flow knob can change: occupied steps in which the zone's air loop runs
        served = (frame["occupied"] > 0) & (frame["hvac_on"] > 0)
        gap = shortfall(frame["outdoor_air_m3s"], frame["outdoor_air_required_m3s"], served)
        frame["vent_gap"] = gap
        frame["vent_short_h"] = np.where(np.isnan(gap), np.nan, (gap > SHORTFALL_SLACK) * step_hours)
        aggs.update(
            ventilation_short_h=("vent_short_h", lambda x: x.sum(min_count=1)),
            ventilation_worst_shortfall=("vent_gap", "max"),
        )
    per_zone = frame.groupby("zone", sort=False).agg(**aggs).reset_index()
    per_zone.insert(len(share_cols) + 3, "hvac_kwh", per_zone[share_cols].sum(axis=1) if share_cols else np.nan)
    any_outside = outside.groupby(frame["timestamp"]).any()
    area = max(floor_area_m2, 1e-9)
    groups = {kpi: float(by_group[g]) for g, kpi in GROUP_KPI.items()}
    uses = {kpi: float(by_end_use[e]) for e, kpi in END_USE_KPI.items()}
    total = float(sum(groups.values()))
    kpis = RunKPIs(
        **groups,
        total_kwh=total,
        hvac_electricity_kwh_m2=groups["hvac_electricity_kwh"] / area,
        gas_kwh_m2=groups["gas_kwh"] / area,
        total_kwh_m2=total / area,
        **uses,
        reheat_kwh=float(per_zone["reheat_kwh"].sum()),
        discomfort_kh=float(per_zone["discomfort_kh"].mean()) if len(per_zone) else 0.0,
        discomfort_total_kh=float(per_zone["discomfort_kh"].sum()),
        hours_outside_1k=float(any_outside.sum() * step_hours),
        floor_area_m2=floor_area_m2,
        sim_seconds=sim_seconds,
    )
    if has_ventilation and per_zone["ventilation_short_h"].notna().any():
        kpis = dataclasses.replace(
            kpis,
            ventilation_short_h=float(per_zone["ventilation_short_h"].sum()),
            ventilation_worst_shortfall=float(per_zone["ventilation_worst_shortfall"].max()),
        )
    return kpis, per_zone
