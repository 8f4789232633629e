"""Rehearse a deployment in the building model: the EnergyPlus runner plays the building behind a CSV folder.

:class:`SimulatedBuilding` is a controller of :class:`bsel.sim.SimulationRunner` (``runner.run(building)``). At
the start of every step it publishes the runner's state as the building's points (``points.csv``, via
:class:`~bsel.runtime.csv_folder.CsvBuilding`): outdoor temperature and solar, each zone's humidity, temperature
and occupancy, the model's own minimum of the step (``building_min_fraction``) and, for the step that just ended,
the fraction that was in effect (the command while the air loop ran, 0 while it was off), the zone's reheat and
its air loop's cooling energy, whether the air loop ran, and the zone's share of the HVAC energy per carrier.
It then calls :meth:`bsel.runtime.DeployRuntime.step` at the step's time, reads ``setpoints.csv`` and applies
each written setpoint; a released zone, or one never commanded, runs the model's own minimum (the building's
controller). The runtime sees nothing but the folder, as on site.

Points the runner does not hand a controller are not published: the fan energy and the thermostat setpoints
(optional log columns). ``freeze`` stops chosen points from updating from a given step on (their value and time
stay those of the step before), to rehearse a frozen sensor.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from bsel.energy import CARRIER_GROUPS, group_column
from bsel.runtime.csv_folder import CsvBuilding
from bsel.runtime.loop import DeployRuntime, StepReport
from bsel.runtime.points import BUILDING_MIN, SITE, point_name

__all__ = ["SimulatedBuilding"]


class SimulatedBuilding:
    """A runner controller that plays the building for a :class:`~bsel.runtime.DeployRuntime` on a CSV folder.

    Parameters
    ----------
    runtime : the runtime, on a :class:`~bsel.runtime.csv_folder.CsvFolderTransport` of ``building``'s folder.
    building : the building side of the same folder.
    zones : the runner's zones (``runner.zones``), in its order.
    freeze : point name -> first step at which it stops updating.

    Attributes
    ----------
    reports : the runtime's :class:`~bsel.runtime.loop.StepReport` of every step.
    applied : ``[K, Z]`` the minimum fraction this controller returned each step (NaN before it ran).
    """

    #: the runner computes each zone's share of the HVAC energy per carrier for this controller
    needs_zone_energy = True

    def __init__(
        self,
        runtime: DeployRuntime,
        building: CsvBuilding,
        zones: Sequence[str],
        freeze: Mapping[str, int] | None = None,
    ):
        self.runtime = runtime
        self.building = building
        self.zones = list(zones)
        self.freeze = dict(freeze or {})
        self.reports: list[StepReport] = []
        self._applied: list[np.ndarray] = []
        self._index = {z.lower(): i for i, z in enumerate(self.zones)}

    @property
    def applied(self) -> np.ndarray:
        return np.array(self._applied)

    def __call__(self, states: np.ndarray, info) -> np.ndarray:
        k = int(info.step)
        values: dict[str, float] = {
            point_name(SITE, "outdoor_temp_c"): float(states[0, 0]),
            point_name(SITE, "direct_solar_w_m2"): float(states[0, 1]),
        }
        for i, zone in enumerate(self.zones):
            values[point_name(zone, "zone_rh_pct")] = float(states[i, 3])
            values[point_name(zone, "zone_temp_c")] = float(states[i, 4])
            values[point_name(zone, "occupied")] = float(states[i, 5])
            values[point_name(zone, BUILDING_MIN)] = float(info.default_action[i])
            if k > 0:
                on = bool(info.hvac_on[i])
                values[point_name(zone, "action")] = float(self._applied[-1][i]) if on else 0.0
                values[point_name(zone, "reheat_kwh")] = float(info.reheat_kwh[i])
                values[point_name(zone, "cooling_kwh")] = float(info.cooling_kwh[i])
                values[point_name(zone, "hvac_on")] = 1.0 if on else 0.0
                if info.zone_energy is not None:
                    for g, group in enumerate(CARRIER_GROUPS):
                        values[point_name(zone, group_column(group))] = float(info.zone_energy[i, g])
        for name, first in self.freeze.items():
            if k >= first:
                values.pop(name, None)
        self.building.publish(values, info.timestamp)
        self.reports.append(self.runtime.step(info.timestamp))
        out = np.array(info.default_action, dtype=float, copy=True)
        for zone, value in self.building.commands().items():
            i = self._index.get(zone.lower())
            if i is not None and value is not None:
                out[i] = value
        self._applied.append(out.copy())
        return out
