"""The points the runtime reads and writes, their names, units and accepted ranges (no torch, no pandas).

A *point* is one value the building publishes with the time it was measured: ``site/<name>`` for the building's
own (outdoor) points and ``<zone>/<name>`` for a zone's. The runtime reads:

- the policy inputs (:data:`SITE_INPUTS`, :data:`ZONE_INPUTS`; the hour comes from the runtime's clock), in the
  state order of the exported models (``manifest["state_names"]``, :data:`STATE_NAMES`);
- ``<zone>/building_min_fraction``: the minimum fraction the building's own controller sets now, the floor of a zone
  whose manifest gives none (a scheduled minimum);
- the log points (:data:`LOG_POINTS`): what happened during the step that ended at the point's time (the fraction
  in effect, the energies, the air loop's state), which complete the previous step's row of the runtime's log.

It writes one setpoint per zone: the VAV box minimum air-flow fraction, or a release (hand-back to the
building's controller).

The names and ranges are those of the bsel log format (``bsel.logs.schema``, ``docs/LOG_FORMAT.md``); they are
repeated here because that module imports the training stack, and a test keeps the two identical.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass

from bsel.energy import CARRIER_GROUPS, group_column

__all__ = [
    "BUILDING_MIN",
    "INPUT_RANGES",
    "LOG_POINTS",
    "LOG_REQUIRED",
    "Reading",
    "SITE",
    "SITE_INPUTS",
    "STATE_NAMES",
    "ZONE_INPUTS",
    "point_name",
]

#: State order of the exported models (``bsel.spaces.STATE_NAMES``; the manifest's ``state_names``).
STATE_NAMES: tuple[str, ...] = (
    "outdoor_temp_c",
    "direct_solar_w_m2",
    "hour",
    "zone_rh_pct",
    "zone_temp_c",
    "occupied",
)
#: The prefix of the building-wide points.
SITE = "site"
#: Building-wide inputs (``site/<name>``).
SITE_INPUTS: tuple[str, ...] = ("outdoor_temp_c", "direct_solar_w_m2")
#: Per-zone inputs (``<zone>/<name>``); ``occupied`` is 0 or 1.
ZONE_INPUTS: tuple[str, ...] = ("zone_rh_pct", "zone_temp_c", "occupied")
#: The building controller's own minimum fraction of the zone now (``<zone>/building_min_fraction``).
BUILDING_MIN = "building_min_fraction"
#: Log points of a zone, the value over the step that ended at the point's time; the first four are required
#: columns of the log format, the others optional.
LOG_REQUIRED: tuple[str, ...] = ("action", "reheat_kwh", "cooling_kwh", "hvac_on")
LOG_POINTS: tuple[str, ...] = (
    *LOG_REQUIRED,
    "fan_kwh",
    "heating_setpoint_c",
    "cooling_setpoint_c",
    *(group_column(g) for g in CARRIER_GROUPS),
)
#: Accepted range (inclusive) of each input and log point, those of the log format; a value outside is refused.
INPUT_RANGES: dict[str, tuple[float | None, float | None]] = {
    "outdoor_temp_c": (-70.0, 60.0),
    "direct_solar_w_m2": (0.0, 1400.0),
    "zone_rh_pct": (0.0, 100.0),
    "zone_temp_c": (-30.0, 70.0),
    "occupied": (0.0, 1.0),
    BUILDING_MIN: (0.0, 1.0),
    "action": (0.0, 1.0),
    "reheat_kwh": (0.0, None),
    "cooling_kwh": (0.0, None),
    "hvac_on": (0.0, 1.0),
    "fan_kwh": (0.0, None),
    "heating_setpoint_c": (-30.0, 60.0),
    "cooling_setpoint_c": (-30.0, 70.0),
    **{group_column(g): (0.0, None) for g in CARRIER_GROUPS},
}
#: Points that must be exactly 0 or 1.
FLAGS: frozenset[str] = frozenset({"occupied", "hvac_on"})


def point_name(owner: str, name: str) -> str:
    """``"<owner>/<name>"``: ``owner`` is a zone or :data:`SITE`."""
    return f"{owner}/{name}"


@dataclass(frozen=True)
class Reading:
    """One point's latest value and the time it was measured (local standard time, naive)."""

    value: float
    timestamp: dt.datetime


def range_problem(name: str, value: float) -> str | None:
    """Why ``value`` is not acceptable for point ``name`` (``None`` when it is)."""
    if not math.isfinite(value):
        return f"{value!r} is not a finite number"
    if name in FLAGS and value not in (0.0, 1.0):
        return f"{value:g} is not 0 or 1"
    low, high = INPUT_RANGES.get(name, (None, None))
    if low is not None and value < low:
        return f"{value:g} is below the minimum {low:g}"
    if high is not None and value > high:
        return f"{value:g} is above the maximum {high:g}"
    return None
