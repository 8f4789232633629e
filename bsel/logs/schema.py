"""The bsel log format: one CSV row per (timestamp, zone), 15-minute steps.

A row describes one control step of one VAV zone: the state observed at the start of the step, the minimum
air-flow fraction in effect during the step (the logged action), and the energy used during the step. This is the
format the runner records, ``bsel logs generate`` writes and ``bsel logs check`` / :func:`bsel.logs.load_logs`
validate. See ``docs/LOG_FORMAT.md`` for the engineer-facing description.

Timestamps are ``YYYY-MM-DD HH:MM`` (local standard time, start of the step); simulated logs use the year
:data:`SIM_YEAR`. Energies are kWh per step; a hot-water reheat coil reports its thermal heating energy.
"""

from __future__ import annotations

from dataclasses import dataclass

from bsel.energy import CARRIER_GROUPS, group_column
from bsel.spaces import SIM_YEAR, STATE_NAMES, STEP_MINUTES, STEPS_PER_HOUR


@dataclass(frozen=True)
class Column:
    """One column of the log format.

    Attributes
    ----------
    name : CSV header, exact and lower-case.
    unit : physical unit, for documentation and the app.
    kind : ``"timestamp"``, ``"text"``, ``"float"``, ``"int"`` or ``"flag"`` (0/1).
    low, high : inclusive physical range (``None``: unbounded on that side).
    required : whether every log must have it.
    description : what the value means.
    """

    name: str
    unit: str
    kind: str
    low: float | None
    high: float | None
    required: bool
    description: str


COLUMNS: tuple[Column, ...] = (
    Column("timestamp", "YYYY-MM-DD HH:MM", "timestamp", None, None, True, "start of the 15-minute step"),
    Column("zone", "-", "text", None, None, True, "EnergyPlus zone name of the VAV zone"),
    Column("outdoor_temp_c", "degC", "float", -70.0, 60.0, True, "outdoor dry-bulb temperature"),
    Column("direct_solar_w_m2", "W/m2", "float", 0.0, 1400.0, True, "direct solar radiation rate per area"),
    Column("hour", "h", "int", 0, 23, True, "hour of day, 0-23"),
    Column("zone_rh_pct", "%", "float", 0.0, 100.0, True, "zone air relative humidity"),
    Column("zone_temp_c", "degC", "float", -30.0, 70.0, True, "zone mean air temperature"),
    Column("occupied", "0/1", "flag", 0, 1, True, "1 when the zone has occupants"),
    Column(
        "action",
        "fraction",
        "float",
        0.0,
        1.0,
        True,
        "VAV box minimum air-flow fraction in effect during the step (0 while the air loop is off)",
    ),
    Column("reheat_kwh", "kWh", "float", 0.0, None, True, "zone VAV reheat coil energy in the step"),
    Column(
        "cooling_kwh",
        "kWh",
        "float",
        0.0,
        None,
        True,
        "cooling coil energy of the air loop serving the zone, in the step",
    ),
    Column("hvac_on", "0/1", "flag", 0, 1, True, "1 when the zone's air loop ran during the step"),
    Column("fan_kwh", "kWh", "float", 0.0, None, False, "fan energy of the zone's air loop in the step"),
    Column("heating_setpoint_c", "degC", "float", -30.0, 60.0, False, "zone thermostat heating setpoint"),
    Column("cooling_setpoint_c", "degC", "float", -30.0, 70.0, False, "zone thermostat cooling setpoint"),
    *(
        Column(
            group_column(group),
            "kWh",
            "float",
            0.0,
            None,
            False,
            f"the zone's share of the building's HVAC energy in {label.split(' (')[0].lower()} in the step "
            "(own reheat plus a supply-air share of the shared air-loop and plant energy)",
        )
        for group, label in CARRIER_GROUPS.items()
    ),
)
COLUMN_BY_NAME: dict[str, Column] = {c.name: c for c in COLUMNS}
REQUIRED_COLUMNS: tuple[str, ...] = tuple(c.name for c in COLUMNS if c.required)
OPTIONAL_COLUMNS: tuple[str, ...] = tuple(c.name for c in COLUMNS if not c.required)
ALL_COLUMNS: tuple[str, ...] = tuple(c.name for c in COLUMNS)

assert REQUIRED_COLUMNS[2:8] == STATE_NAMES  # state columns are in the policies' state order

__all__ = [
    "ALL_COLUMNS",
    "COLUMNS",
    "COLUMN_BY_NAME",
    "Column",
    "OPTIONAL_COLUMNS",
    "REQUIRED_COLUMNS",
    "SIM_YEAR",
    "STATE_NAMES",
    "STEPS_PER_HOUR",
    "STEP_MINUTES",
]
