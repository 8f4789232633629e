"""Each zone's outdoor-air requirement, read from the model, and the check of the air it gets in a run.

The knob bsel turns, the VAV box's minimum air flow, is where a zone's ventilation comes from when it needs
neither heating nor cooling. The requirement of a zone is the ``DesignSpecification:OutdoorAir`` the system uses
for it: the one its ``Controller:MechanicalVentilation`` names (the outdoor-air controller of its air loop), else
the one of its ``Sizing:Zone``. Per step it is, by the object's ``outdoor_air_method``:

- ``Flow/Person``: people in the zone (the run's occupant count) times the flow per person;
- ``Flow/Area``: floor area times the flow per area; ``Flow/Zone``: the flow per zone;
- ``AirChanges/Hour``: the zone volume times the air changes, over 3600 s (only where the model states a volume);
- ``Sum`` / ``Maximum``: the sum / the largest of the above.

What a zone gets is EnergyPlus's own report of it, ``Zone Mechanical Ventilation Standard Density Volume Flow
Rate`` (its supply air times its air loop's outdoor-air fraction, m3/s). A run's ventilation KPIs count the
zone-hours in which a zone is occupied, its air loop runs (what the minimum-flow knob can change) and it got
less than the requirement (with 1 % slack for the solver's rounding), and the worst shortfall
(``1 - delivered / required``). A model without a requirement for a zone states that
absence (no requirement, KPIs NaN for that zone), never a zero; the minimum fraction the model sets is then the
zone's floor (:class:`bsel.sim.PatchOptions` ``ventilation_floor``).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "DELIVERED_VARIABLE",
    "SHORTFALL_SLACK",
    "OutdoorAirRequirement",
    "zone_requirements",
]

#: EnergyPlus's report of the outdoor air a zone gets through its air loop (m3/s at standard density).
DELIVERED_VARIABLE = "Zone Mechanical Ventilation Standard Density Volume Flow Rate"
#: A step counts as short when the zone gets less than ``(1 - SHORTFALL_SLACK)`` of its requirement.
SHORTFALL_SLACK = 0.01

_METHODS = ("Flow/Person", "Flow/Area", "Flow/Zone", "AirChanges/Hour", "Sum", "Maximum")


@dataclass(frozen=True)
class OutdoorAirRequirement:
    """A zone's outdoor-air requirement (a ``DesignSpecification:OutdoorAir``), SI units.

    Attributes
    ----------
    name : the object's name; ``source`` : what points to it (``Controller:MechanicalVentilation`` or
        ``Sizing:Zone``).
    method : its ``outdoor_air_method``.
    per_person_m3s, per_area_m3s_m2, per_zone_m3s, ach : its flows (0 where not given).
    """

    name: str
    source: str
    method: str
    per_person_m3s: float = 0.0
    per_area_m3s_m2: float = 0.0
    per_zone_m3s: float = 0.0
    ach: float = 0.0

    def required_m3s(self, occupants: np.ndarray, area_m2: float, volume_m3: float | None) -> np.ndarray:
        """The requirement per step (m3/s) for occupant counts ``[K]``."""
        occupants = np.asarray(occupants, dtype=float)
        parts = {
            "Flow/Person": self.per_person_m3s * occupants,
            "Flow/Area": np.full_like(occupants, self.per_area_m3s_m2 * area_m2),
            "Flow/Zone": np.full_like(occupants, self.per_zone_m3s),
            "AirChanges/Hour": np.full_like(occupants, self.ach * (volume_m3 or 0.0) / 3600.0),
        }
        if self.method == "Sum":
            return sum(parts.values())
        if self.method == "Maximum":
            return np.maximum.reduce(list(parts.values()))
        return parts[self.method]


def _number(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return 0.0  # "autosize" or absent: nothing required by that part


def _requirement(epjson: dict, name: str, source: str) -> OutdoorAirRequirement | None:
    objects = {k.lower(): (k, v) for k, v in epjson.get("DesignSpecification:OutdoorAir", {}).items()}
    found = objects.get(str(name).lower())
    if found is None:
        return None
    key, obj = found
    method = obj.get("outdoor_air_method", "Flow/Person")
    if method not in _METHODS:  # e.g. the indoor-air-quality procedure: no flow bsel can check
        return None
    return OutdoorAirRequirement(
        name=key,
        source=source,
        method=method,
        per_person_m3s=_number(obj.get("outdoor_air_flow_per_person", 0.00944)),
        per_area_m3s_m2=_number(obj.get("outdoor_air_flow_per_zone_floor_area", 0.0)),
        per_zone_m3s=_number(obj.get("outdoor_air_flow_per_zone", 0.0)),
        ach=_number(obj.get("outdoor_air_flow_air_changes_per_hour", 0.0)),
    )


def zone_requirements(epjson: dict, zones: Iterable[str]) -> dict[str, OutdoorAirRequirement | None]:
    """Zone -> its requirement (see the module docstring), ``None`` where the model states none."""
    by_zone: dict[str, tuple[str, str]] = {}
    for ctrl in epjson.get("Controller:MechanicalVentilation", {}).values():
        for spec in ctrl.get("zone_specifications", []) or []:
            zone, dsoa = spec.get("zone_or_zonelist_name"), spec.get("design_specification_outdoor_air_object_name")
            if zone and dsoa:
                by_zone.setdefault(str(zone).lower(), (dsoa, "Controller:MechanicalVentilation"))
    for sizing in epjson.get("Sizing:Zone", {}).values():
        zone, dsoa = sizing.get("zone_or_zonelist_name"), sizing.get("design_specification_outdoor_air_object_name")
        if zone and dsoa:
            by_zone.setdefault(str(zone).lower(), (dsoa, "Sizing:Zone"))
    out: dict[str, OutdoorAirRequirement | None] = {}
    for zone in zones:
        ref = by_zone.get(zone.lower())
        out[zone] = _requirement(epjson, ref[0], ref[1]) if ref else None
    return out


def zone_volumes(epjson: dict, zones: Iterable[str]) -> dict[str, float | None]:
    """Zone -> its ``volume`` (m3) where the model states a number (``None`` for autocalculate)."""
    objects = {k.lower(): v for k, v in epjson.get("Zone", {}).items()}
    out = {}
    for zone in zones:
        value = (objects.get(zone.lower()) or {}).get("volume")
        out[zone] = float(value) if isinstance(value, int | float) else None
    return out


def shortfall(delivered: np.ndarray, required: np.ndarray, occupied: np.ndarray) -> np.ndarray:
    """Per step, ``1 - delivered / required`` where the zone is occupied and something is required (0 where
    it got enough, NaN where nothing is required or the zone is empty); arrays ``[K]``."""
    delivered, required = np.asarray(delivered, dtype=float), np.asarray(required, dtype=float)
    need = (np.asarray(occupied) > 0) & (required > 0)
    out = np.full(delivered.shape, np.nan)
    out[need] = np.maximum(0.0, 1.0 - delivered[need] / required[need])
    return out
