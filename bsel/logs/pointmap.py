"""The point map: which BMS trend point is which quantity of which zone, air loop or the building.

A point map is a CSV file the engineer writes (from the template :func:`point_map_template` makes from the
building's model, helped by :func:`suggest_points`), one row per trend point::

    point,role,zone,unit,series,design_max,design_max_unit
    AHU-1/VAV-2-14/ZN-T,zone_temp,Perimeter_mid_ZN_1,degF,,,
    AHU-1/VAV-2-14/FLOW-MIN-SP,min_flow_setpoint,Perimeter_mid_ZN_1,CFM,,1200,CFM
    AHU-1/SF-S,fan_status,PACU_VAV_mid,-,,,
    MAIN-ELEC-KWH,meter_electricity,,kWh,cumulative,,

``zone`` is an EnergyPlus zone for zone roles, an ``AirLoopHVAC`` for air-loop roles and blank for building
roles. The roles, their scope, unit dimension and resampling rule are :data:`ROLES` (``docs/IMPORT.md``).
"""

from __future__ import annotations

import csv
import difflib
import io
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from bsel.energy import CARRIER_GROUPS
from bsel.logs.errors import LogIssue, TrendImportError
from bsel.logs.units import UnitError, convert

__all__ = [
    "IGNORE",
    "MAP_COLUMNS",
    "ROLES",
    "ROLE_BY_NAME",
    "MappedPoint",
    "PointMap",
    "Role",
    "Suggestion",
    "point_map_template",
    "read_point_map",
    "suggest_points",
    "write_point_map_template",
]


@dataclass(frozen=True)
class Role:
    """What a trend point can stand for.

    Attributes
    ----------
    name : the role's name in the point map.
    scope : ``"zone"``, ``"loop"`` (an air loop) or ``"building"``.
    unit : the pint unit the values are converted to (``"kWh|kW"``: a meter, energy or power).
    what : the quantity in words, for messages.
    resample : how samples become 15-minute steps: ``"mean"``, ``"last"``, ``"integrate"`` (power -> energy)
        or ``"meter"`` (cumulative or interval energy, or power).
    description : what the point is.
    """

    name: str
    scope: str
    unit: str
    what: str
    resample: str
    description: str


ROLES: tuple[Role, ...] = (
    Role("outdoor_temp", "building", "degC", "a temperature", "mean", "outdoor air dry-bulb temperature"),
    Role("solar", "building", "W/m**2", "an irradiance", "mean", "direct (beam) solar irradiance, per area"),
    Role("zone_temp", "zone", "degC", "a temperature", "mean", "zone (space) air temperature"),
    Role("zone_rh", "zone", "percent", "a relative humidity", "mean", "zone air relative humidity"),
    Role("occupancy", "zone", "dimensionless", "an on/off flag", "last", "occupancy sensor or occupied mode, 0/1"),
    Role("heating_setpoint", "zone", "degC", "a temperature", "last", "zone heating setpoint in effect"),
    Role("cooling_setpoint", "zone", "degC", "a temperature", "last", "zone cooling setpoint in effect"),
    Role(
        "min_flow_setpoint", "zone", "m**3/s", "a flow", "last", "VAV box minimum air-flow setpoint (needs design_max)"
    ),
    Role("min_flow_fraction", "zone", "dimensionless", "a fraction", "last", "VAV box minimum flow as a share of max"),
    Role("airflow", "zone", "m**3/s", "a flow", "mean", "VAV box (discharge) air flow"),
    Role("discharge_temp", "zone", "degC", "a temperature", "mean", "VAV box discharge air temperature"),
    Role("reheat_power", "zone", "kW", "a power", "integrate", "reheat coil power (electric or thermal)"),
    Role("supply_temp", "loop", "degC", "a temperature", "mean", "air-handler supply (discharge) air temperature"),
    Role("fan_status", "loop", "dimensionless", "an on/off flag", "last", "supply fan status, 0/1"),
    Role("fan_power", "loop", "kW", "a power", "integrate", "supply fan electric power"),
    Role("cooling_power", "loop", "kW", "a power", "integrate", "cooling coil power of the air handler"),
    *(
        Role(
            f"meter_{group}",
            "building",
            "kWh|kW",
            "an energy or a power",
            "meter",
            f"the building's HVAC {label.split(' (')[0].lower()} meter",
        )
        for group, label in CARRIER_GROUPS.items()
    ),
)
ROLE_BY_NAME: dict[str, Role] = {r.name: r for r in ROLES}
#: The point map's columns (the first four are required in the header).
MAP_COLUMNS: tuple[str, ...] = ("point", "role", "zone", "unit", "series", "design_max", "design_max_unit")
#: The role of a point the export has but the import does not use.
IGNORE = "ignore"
_SERIES = {"": "sampled", "sampled": "sampled", "cov": "cov", "cumulative": "cumulative", "interval": "interval"}


@dataclass(frozen=True)
class MappedPoint:
    """One row of a point map, checked against the model.

    Attributes
    ----------
    point : the BMS point name, exact.
    role : a :class:`Role` name.
    target : the zone, air loop (model spelling) or ``""`` for the building.
    unit : the point's unit, as written.
    series : ``"sampled"`` (regular samples), ``"cov"`` (change of value: each value holds until the next),
        ``"cumulative"`` (a meter's running total) or ``"interval"`` (a meter's energy per reading interval,
        stamped at the interval's start).
    design_max_m3s : the box's design maximum flow (m3/s), for ``min_flow_setpoint`` only.
    line : the map's CSV line (header = 1).
    """

    point: str
    role: str
    target: str
    unit: str
    series: str
    design_max_m3s: float | None
    line: int


@dataclass(frozen=True)
class PointMap:
    """A checked point map: its rows and where it came from."""

    points: tuple[MappedPoint, ...]
    source: str

    def by_point(self) -> dict[str, MappedPoint]:
        return {p.point: p for p in self.points}

    def find(self, role: str, target: str = "") -> MappedPoint | None:
        """The point of ``role`` for ``target`` (a zone, loop or ``""``), or ``None``."""
        for p in self.points:
            if p.role == role and p.target == target:
                return p
        return None


def _targets(model) -> tuple[dict[str, str], dict[str, str]]:
    zones = {z.lower(): z for z in model.zone_names}
    loops = {n.lower(): n for n in model.air_loops}
    return zones, loops


def read_point_map(source, model, *, name: str | None = None) -> PointMap:
    """Read and check a point map CSV (a path, bytes or text buffer) against ``model`` (a ``BuildingModel``).

    Every problem is reported at once in a :class:`TrendImportError` naming the map's file, line and field:
    unknown role, a zone the model lacks, a unit of the wrong dimension, a point mapped twice, a role mapped twice
    for one zone, a ``min_flow_setpoint`` without its design maximum.
    """
    text, fname = _read_text(source, name)
    rows = list(csv.reader(io.StringIO(text)))
    issues: list[LogIssue] = []
    if not rows:
        raise TrendImportError([LogIssue(fname, None, None, "the point map is empty")])
    header = [h.strip().lower() for h in rows[0]]
    missing = [c for c in MAP_COLUMNS[:4] if c not in header]
    if missing:
        raise TrendImportError(
            [
                LogIssue(
                    fname, 1, None, f"missing column(s) {', '.join(missing)}; a point map has {', '.join(MAP_COLUMNS)}"
                )
            ]
        )
    zones, loops = _targets(model)
    points: list[MappedPoint] = []
    seen: dict[str, int] = {}
    slots: dict[tuple[str, str], int] = {}
    for k, raw in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in raw):
            continue
        row = {h: (raw[i].strip() if i < len(raw) else "") for i, h in enumerate(header)}
        point, role_name, zone, unit = row["point"], row["role"].lower(), row["zone"], row["unit"]
        if not point:
            continue  # a template row the engineer left unfilled
        bad = len(issues)
        if point in seen:
            issues.append(LogIssue(fname, k, "point", f"point '{point}' is mapped twice (also on line {seen[point]})"))
        seen[point] = k
        if role_name == IGNORE:
            points.append(MappedPoint(point, IGNORE, "", unit, "sampled", None, k))
            continue
        role = ROLE_BY_NAME.get(role_name)
        if role is None:
            close = difflib.get_close_matches(role_name, ROLE_BY_NAME, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else f"; roles are {', '.join(ROLE_BY_NAME)}"
            issues.append(LogIssue(fname, k, "role", f"'{row['role']}' is not a role{hint}"))
            continue
        target = ""
        if role.scope == "zone":
            target = zones.get(zone.lower(), "")
            if not target:
                close = difflib.get_close_matches(zone, list(zones.values()), n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                issues.append(LogIssue(fname, k, "zone", f"zone '{zone}' is not a VAV zone of the model{hint}"))
        elif role.scope == "loop":
            target = loops.get(zone.lower(), "")
            if not target:
                issues.append(
                    LogIssue(
                        fname,
                        k,
                        "zone",
                        f"'{zone}' is not an air loop of the model (role {role.name} belongs to an air loop: "
                        f"{', '.join(loops.values())})",
                    )
                )
        elif zone and zone.lower() != "building":
            issues.append(LogIssue(fname, k, "zone", f"role {role.name} is the building's: leave 'zone' blank"))
        series = _SERIES.get(row.get("series", "").lower())
        if series is None:
            issues.append(LogIssue(fname, k, "series", f"'{row['series']}' is not one of {', '.join(_SERIES)}"))
        for expected in role.unit.split("|"):
            try:
                convert([1.0], unit, expected, f"{role.what} (role {role.name})")
                break
            except UnitError as exc:
                err = exc
        else:
            issues.append(LogIssue(fname, k, "unit", str(err)))
        design = None
        if role.name == "min_flow_setpoint":
            try:
                value = float(row.get("design_max", ""))
                design = float(convert([value], row.get("design_max_unit") or unit, "m**3/s", "a flow")[0])
                if not design > 0:
                    raise ValueError
            except (UnitError, ValueError):
                issues.append(
                    LogIssue(
                        fname,
                        k,
                        "design_max",
                        f"'{row.get('design_max', '')}' is not a positive design maximum flow: a min_flow_setpoint "
                        "needs the box's design maximum flow (design_max, design_max_unit)",
                    )
                )
        key = (role.name, target)
        if key in slots and target is not None:
            issues.append(
                LogIssue(fname, k, "role", f"{role.name} of '{target or 'the building'}' is also on line {slots[key]}")
            )
        slots[key] = k
        if len(issues) == bad:
            points.append(MappedPoint(point, role.name, target, unit, series, design, k))
    if issues:
        raise TrendImportError(issues)
    return PointMap(tuple(points), fname)


def point_map_template(model) -> list[dict[str, str]]:
    """The rows of a point-map template for ``model``: every role of every zone, air loop and the building,
    with ``point`` and ``unit`` blank for the engineer (rows left without a point are ignored when read)."""
    rows: list[dict[str, str]] = []
    for role in ROLES:
        if role.scope == "building":
            rows.append(_template_row(role, ""))
    for loop in model.air_loops:
        rows += [_template_row(r, loop) for r in ROLES if r.scope == "loop"]
    for zone in model.zone_names:
        rows += [_template_row(r, zone) for r in ROLES if r.scope == "zone"]
    return rows


def _template_row(role: Role, target: str) -> dict[str, str]:
    series = "cumulative" if role.resample == "meter" else ""
    return {
        "point": "",
        "role": role.name,
        "zone": target,
        "unit": "",
        "series": series,
        "design_max": "",
        "design_max_unit": "",
    }


def write_point_map_template(model, out: str | Path, points: Sequence[str] = ()) -> Path:
    """Write the point-map template of ``model`` to ``out`` (CSV) and return its path.

    With ``points`` (the point names of an export), each suggestion of :func:`suggest_points` fills the
    ``point`` and ``unit`` of its template row, for the engineer to confirm.
    """
    rows = point_map_template(model)
    index = {(r["role"], r["zone"]): r for r in rows}
    for s in suggest_points(points, model):
        row = index.get((s.role, s.target))
        if row is not None and not row["point"]:
            row["point"], row["unit"] = s.point, s.unit
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(MAP_COLUMNS), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return out


@dataclass(frozen=True)
class Suggestion:
    """A guess, from a point's name, of its role, target and unit; for the engineer to confirm."""

    point: str
    role: str
    target: str
    unit: str
    reason: str


# (regex on the point name's last segment, upper-case, role, usual unit); first match wins
_PATTERNS: tuple[tuple[str, str, str], ...] = (
    (r"^(OA-?T|OAT|OUTSIDE-?AIR-?TEMP)$", "outdoor_temp", "degF"),
    (r"^(SOLAR|PYRANOMETER|SOL-?RAD)$", "solar", "W/m2"),
    (r"^(ZN-?T|ZNT|SPACE-?T(EMP)?|RM-?T(EMP)?)$", "zone_temp", "degF"),
    (r"^(ZN-?RH|RH|SPACE-?RH)$", "zone_rh", "%"),
    (r"^(OCC|OCC-?S(TATUS)?|OCC-?MODE)$", "occupancy", "-"),
    (r"^(HTG-?SP|ZN-?HTG-?SP|HEAT-?SP)$", "heating_setpoint", "degF"),
    (r"^(CLG-?SP|ZN-?CLG-?SP|COOL-?SP)$", "cooling_setpoint", "degF"),
    (r"^(FLOW-?MIN-?SP|MIN-?FLOW(-?SP)?|AF-?MIN-?SP)$", "min_flow_setpoint", "CFM"),
    (r"^(FLOW|AIRFLOW|DA-?FLOW|AF)$", "airflow", "CFM"),
    (r"^(DA-?T|DAT|DISCH-?T(EMP)?)$", "discharge_temp", "degF"),
    (r"^(SA-?T|SAT)$", "supply_temp", "degF"),
    (r"^(SF-?S|FAN-?S(TATUS)?|SF-?STATUS)$", "fan_status", "-"),
    (r"^(SF-?KW|FAN-?KW)$", "fan_power", "kW"),
    (r"^(CLG-?KW|CHW-?KW|COOL-?KW)$", "cooling_power", "kW"),
)


def suggest_points(points: Iterable[str], model) -> list[Suggestion]:
    """Guess the role and target of each point from its name (``AHU-1/VAV-2-14/ZN-T``: zone temperature).

    The role comes from the name's last segment (:data:`_PATTERNS`); the target from a segment before it that
    is a model zone or air-loop name (case-insensitive), or the closest one (``difflib``, ratio >= 0.8), else
    blank. Points matched by nothing are left out. Every suggestion is for the engineer to confirm in the map;
    none is used unconfirmed.
    """
    zones, loops = _targets(model)
    out: list[Suggestion] = []
    for point in points:
        parts = [p for p in re.split(r"[/.:]", point) if p]
        if not parts:
            continue
        last = parts[-1].upper().replace("_", "-")
        match = next(((r, u) for pattern, r, u in _PATTERNS if re.match(pattern, last)), None)
        if match is None:
            continue
        role_name, unit = match
        role = ROLE_BY_NAME[role_name]
        pool = {"zone": zones, "loop": loops}.get(role.scope, {})
        target, reason = "", f"'{parts[-1]}' reads as {role.description}"
        if pool:
            heads = [x.lower() for x in parts[:-1]]
            exact = [x for x in heads if x in pool]
            close = exact or [m for x in heads for m in difflib.get_close_matches(x, list(pool), n=1, cutoff=0.8)]
            if close:
                target = pool[close[-1]]
                reason += f"; '{'/'.join(parts[:-1])}' names {role.scope} '{target}'"
        out.append(Suggestion(point, role_name, target, unit, reason))
    return out


def _read_text(source, name: str | None) -> tuple[str, str]:
    """The text and display name of a path, bytes or text/bytes buffer."""
    if isinstance(source, (str, Path)) and not isinstance(source, bytes):
        path = Path(source)
        return path.read_text(encoding="utf-8-sig"), name or path.name
    if isinstance(source, (bytes, bytearray, memoryview)):
        return bytes(source).decode("utf-8-sig"), name or "<map>"
    data = source.read()
    fname = name or getattr(source, "name", "<map>")
    return (data.decode("utf-8-sig") if isinstance(data, bytes) else data), Path(str(fname)).name
