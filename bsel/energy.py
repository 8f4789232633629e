"""What bsel counts as HVAC energy: the one home of the carriers and end uses.

HVAC energy is what EnergyPlus meters under the end uses Heating, Cooling, Fans, Pumps, Heat Rejection,
Humidification and Heat Recovery, in every carrier (electricity, natural gas, other fuels, district heating and
cooling). Water systems (service hot water), lighting, equipment, refrigeration and generators are not HVAC.
The plant is included: a boiler's gas is metered under Heating, its pumps under Pumps, a cooling tower under
Heat Rejection.

EnergyPlus creates an end-use meter ``<EndUse>:<Resource>`` only when the model has something that uses that
resource for that end use, so a meter that does not exist means "nothing in this model": the runner resolves the
handle of every pair once and records which exist (:attr:`bsel.sim.SimulationResult.meters_present`); a run never
invents a value for a meter it could not read.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "CARRIERS",
    "CARRIER_GROUPS",
    "END_USES",
    "END_USE_KEYS",
    "CARRIER_BY_KEY",
    "CARRIER_BY_RESOURCE",
    "END_USE_KPI",
    "GROUP_KPI",
    "Carrier",
    "EndUse",
    "group_column",
    "heating_coil_carrier",
    "heating_coil_variable",
    "meter_name",
]


@dataclass(frozen=True)
class Carrier:
    """An energy carrier: bsel key, EnergyPlus resource name (as in meter names), display label, and the carrier
    group it is reported and weighted in (:data:`CARRIER_GROUPS`)."""

    key: str
    resource: str
    label: str
    group: str


@dataclass(frozen=True)
class EndUse:
    """An HVAC end use: bsel key, EnergyPlus end-use meter prefix and a display label."""

    key: str
    meter_prefix: str
    label: str


#: The carrier groups bsel reports and an objective weighs, with display labels. Every EnergyPlus resource
#: belongs to one; the KPIs hold one total per group (``<group>_kwh``, natural gas as ``gas_kwh``).
CARRIER_GROUPS: dict[str, str] = {
    "electricity": "Electricity",
    "natural_gas": "Natural gas",
    "district_heating": "District heating",
    "district_cooling": "District cooling",
    "other_fuels": "Other fuels (propane, oil, diesel, gasoline, coal, other)",
}

CARRIERS: tuple[Carrier, ...] = (
    Carrier("electricity", "Electricity", "Electricity", "electricity"),
    Carrier("natural_gas", "NaturalGas", "Natural gas", "natural_gas"),
    Carrier("propane", "Propane", "Propane", "other_fuels"),
    Carrier("fuel_oil_1", "FuelOilNo1", "Fuel oil no. 1", "other_fuels"),
    Carrier("fuel_oil_2", "FuelOilNo2", "Fuel oil no. 2", "other_fuels"),
    Carrier("diesel", "Diesel", "Diesel", "other_fuels"),
    Carrier("gasoline", "Gasoline", "Gasoline", "other_fuels"),
    Carrier("coal", "Coal", "Coal", "other_fuels"),
    Carrier("other_fuel_1", "OtherFuel1", "Other fuel 1", "other_fuels"),
    Carrier("other_fuel_2", "OtherFuel2", "Other fuel 2", "other_fuels"),
    Carrier("district_cooling", "DistrictCooling", "District cooling", "district_cooling"),
    Carrier("district_heating_water", "DistrictHeatingWater", "District heating (water)", "district_heating"),
    Carrier("district_heating_steam", "DistrictHeatingSteam", "District heating (steam)", "district_heating"),
)
CARRIER_BY_RESOURCE: dict[str, Carrier] = {c.resource.lower(): c for c in CARRIERS}
CARRIER_BY_KEY: dict[str, Carrier] = {c.key: c for c in CARRIERS}

END_USES: tuple[EndUse, ...] = (
    EndUse("heating", "Heating", "Heating"),
    EndUse("cooling", "Cooling", "Cooling"),
    EndUse("fans", "Fans", "Fans"),
    EndUse("pumps", "Pumps", "Pumps"),
    EndUse("heat_rejection", "HeatRejection", "Heat rejection"),
    EndUse("humidification", "Humidifier", "Humidification"),
    EndUse("heat_recovery", "HeatRecovery", "Heat recovery"),
)
END_USE_KEYS: tuple[str, ...] = tuple(e.key for e in END_USES)


def meter_name(end_use: EndUse, carrier: Carrier) -> str:
    """The EnergyPlus end-use meter of ``end_use`` in ``carrier``, e.g. ``Heating:NaturalGas``."""
    return f"{end_use.meter_prefix}:{carrier.resource}"


def group_column(group: str) -> str:
    """The log / record column holding a zone's share of the building's HVAC energy in a carrier group (kWh per
    step), e.g. ``zone_natural_gas_kwh``."""
    if group not in CARRIER_GROUPS:
        raise ValueError(f"unknown carrier group {group!r}; expected one of {', '.join(CARRIER_GROUPS)}")
    return f"zone_{group}_kwh"


#: The KPI holding a run's HVAC energy in each carrier group, kWh.
GROUP_KPI: dict[str, str] = {
    "electricity": "hvac_electricity_kwh",
    "natural_gas": "gas_kwh",
    "district_heating": "district_heating_kwh",
    "district_cooling": "district_cooling_kwh",
    "other_fuels": "other_fuels_kwh",
}
#: The KPI holding a run's HVAC energy in each end use (all carriers), kWh.
END_USE_KPI: dict[str, str] = {
    "heating": "heating_kwh",
    "cooling": "cooling_kwh",
    "fans": "fan_kwh",
    "pumps": "pumps_kwh",
    "heat_rejection": "heat_rejection_kwh",
    "humidification": "humidification_kwh",
    "heat_recovery": "heat_recovery_kwh",
}


def heating_coil_carrier(coil_type: str, fuel_type: str | None = None) -> str | None:
    """The carrier key a heating coil's own consumption is metered in, or ``None`` for a coil fed by a plant
    loop (hot water, steam): its energy is heat delivered, paid for by the plant."""
    t = coil_type.lower()
    if t.startswith("coil:heating:water") or t.startswith("coil:heating:steam"):
        return None
    if t in ("coil:heating:fuel", "coil:heating:gas"):
        carrier = CARRIER_BY_RESOURCE.get(str(fuel_type or "NaturalGas").lower())
        return carrier.key if carrier else "natural_gas"
    return "electricity"  # electric and DX / heat-pump heating coils


def heating_coil_variable(coil_type: str, fuel_type: str | None = None) -> str:
    """The EnergyPlus output variable of a heating coil's energy (consumption in its carrier, or heat delivered
    for a plant-fed coil)."""
    carrier = heating_coil_carrier(coil_type, fuel_type)
    if carrier is None:
        return "Heating Coil Heating Energy"
    if carrier == "electricity":
        return "Heating Coil Electricity Energy"
    return f"Heating Coil {CARRIER_BY_KEY[carrier].resource} Energy"
