"""Splitting the building's HVAC energy into zone shares that add up to it, step by step.

The rule (documented for users in ``docs/OBJECTIVE.md``), per 15-minute step and carrier group:

1. **Own reheat.** A zone's VAV reheat coil is its own. An electric (or fuel-fired) coil's consumption is the
   zone's, in that carrier. A hot-water (or steam) coil is paid for by its plant: the plant's heating energy in
   each carrier (the Heating end-use meters minus every heating coil that consumes that carrier itself) is split
   over all the model's hot-water coils in proportion to the heat each delivered, and the reheat coil's part is
   the zone's.
2. **Shared energy.** Everything else (air-loop fans, cooling, air-loop heating coils and their plant share,
   pumps, heat rejection, humidification, heat recovery) is split over the zones in proportion to the supply air
   mass each received in the step (its terminal's outlet node); in a step with no air flow anywhere, in
   proportion to floor area.

So the zone shares of a step add up to the building's metered HVAC energy of that step exactly, and a zone that
raises its minimum flow takes a larger part of the shared energy. What the rule cannot see: a zone's effect on the
shared energy is not its marginal effect (a higher minimum in one zone changes the mixed-air temperature and the
fan's operating point for all), and plant heat that goes to consumers other than hot-water coils (baseboards,
service hot water on the same plant) is counted in the coils' part.
"""

from __future__ import annotations

import numpy as np

__all__ = ["split_zone_energy"]


def split_zone_energy(
    building: np.ndarray,
    heating: np.ndarray,
    zone_reheat: np.ndarray,
    reheat_group: list[int | None],
    coil_consumption: np.ndarray,
    other_water_heat: np.ndarray,
    supply_air: np.ndarray,
    floor_area: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Zone shares of the building's HVAC energy.

    Parameters
    ----------
    building : ``[K, G]`` HVAC energy of the building per step and carrier group (kWh).
    heating : ``[K, G]`` the Heating end use alone (kWh).
    zone_reheat : ``[K, Z]`` each zone's reheat coil energy (kWh): consumption for a coil with its own carrier,
        heat delivered for a hot-water coil.
    reheat_group : ``[Z]`` index of the carrier group each zone's coil consumes, ``None`` for a hot-water coil.
    coil_consumption : ``[K, G]`` consumption of every other heating coil that has its own carrier (air-loop
        electric or gas coils), kWh.
    other_water_heat : ``[K]`` heat delivered by the other hot-water coils (air-loop coils), kWh.
    supply_air : ``[K, Z]`` supply air mass per zone and step (any unit; only ratios matter).
    floor_area : ``[Z]`` floor areas (m2), the weights of a step without air flow.

    Returns
    -------
    zone : ``[K, Z, G]`` each zone's share, kWh; ``zone.sum(axis=1) == building``.
    own : ``[K, Z, G]`` the zone's own-reheat part of it, kWh.
    """
    building = np.asarray(building, dtype=float)
    n_steps, n_groups = building.shape
    zone_reheat = np.asarray(zone_reheat, dtype=float)
    n_zones = zone_reheat.shape[1]
    own = np.zeros((n_steps, n_zones, n_groups))
    water = np.array([g is None for g in reheat_group], dtype=bool)
    for z, g in enumerate(reheat_group):
        if g is not None:
            own[:, z, g] = zone_reheat[:, z]
    if water.any():
        direct_heating = own.sum(axis=1) + coil_consumption  # [K, G] heating coils with their own carrier
        plant = np.maximum(heating - direct_heating, 0.0)
        water_heat = zone_reheat[:, water]
        total_heat = water_heat.sum(axis=1) + np.asarray(other_water_heat, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(total_heat[:, None] > 0, water_heat / total_heat[:, None], 0.0)  # [K, Zw]
        own[:, water, :] = frac[:, :, None] * plant[:, None, :]
    # never attribute more than was metered (numerical noise between variables and meters)
    claimed = own.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(claimed > building, np.where(claimed > 0, building / claimed, 0.0), 1.0)
    own *= scale[:, None, :]
    shared = np.maximum(building - own.sum(axis=1), 0.0)  # [K, G]; no negative rounding residue
    air = np.maximum(np.asarray(supply_air, dtype=float), 0.0)
    total_air = air.sum(axis=1, keepdims=True)
    area = np.asarray(floor_area, dtype=float)
    area_w = area / area.sum() if area.sum() > 0 else np.full(n_zones, 1.0 / n_zones)
    with np.errstate(divide="ignore", invalid="ignore"):
        weights = np.where(total_air > 0, air / total_air, area_w[None, :])
    zone = own + weights[:, :, None] * shared[:, None, :]
    return zone, own
