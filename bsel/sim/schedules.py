"""The model's own schedules evaluated on a calendar: occupancy per zone from its ``People`` objects.

:func:`zone_occupancy` says, per zone and 15-minute step, whether the model has people in the zone: some
``People`` object of the zone has a non-zero number of people and its number-of-people schedule is above 0 in the
step. That is what a bsel simulation logs as ``occupied`` (``Zone People Occupant Count > 0``), computed from
the epJSON without running EnergyPlus, for any dates (the weekday and holiday rules follow the real calendar of
the steps).

Supported, as EnergyPlus reads them: ``Schedule:Compact`` (``Through:`` / ``For:`` / ``Until:`` with
``Interpolate: No``; day types ``Weekdays``, ``Weekends``, ``Monday`` ... ``Sunday``, ``Holiday(s)``,
``AllDays``, ``AllOtherDays``; design and custom days are never simulated days) and ``Schedule:Constant``;
holidays from ``RunPeriodControl:SpecialDays`` of type ``Holiday`` (``"December 25"``, ``"12/25"``,
``"3rd Monday in January"``, ``"Last Monday in May"``; observed on the date itself, like bsel's runs, which
set ``apply_weekend_holiday_rule: No``). A step takes the value in effect at its start, i.e. the value of the
zone timestep that ends there, which is the state a bsel run records at the start of a step (the simulated
logs agree at every step but a run's first, where EnergyPlus still holds its warm-up day's last value).
Times are the model's clock without daylight saving: bsel's runs drop ``RunPeriodControl:DaylightSavingTime``,
so the steps are standard time, like the logs.
"""

from __future__ import annotations

import calendar
import datetime as dt
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from bsel.sim.model import ModelError

__all__ = ["ZoneOccupancy", "holidays", "schedule_values", "zone_occupancy"]

_DAYS = ("monday", "tuesday", "wednesday", "thursday", "friday", "saturday", "sunday")
_NEVER = {"summerdesignday", "winterdesignday", "customday1", "customday2"}  # day types no simulated day has
_ORDINAL = {"1st": 1, "2nd": 2, "3rd": 3, "4th": 4, "5th": 5, "first": 1, "second": 2, "third": 3, "fourth": 4}
_MONTHS = {m.lower(): i for i, m in enumerate(calendar.month_name) if m}
_MONTHS.update({m.lower(): i for i, m in enumerate(calendar.month_abbr) if m})


@dataclass(frozen=True)
class ZoneOccupancy:
    """Occupancy of every zone from the model's schedules.

    Attributes
    ----------
    occupied : ``[K, Z]`` 1.0 where the zone has people in the step, else 0.0 (zones in the model's order).
    schedules : zone -> names of the number-of-people schedules of its ``People`` objects (empty: no people).
    """

    occupied: np.ndarray
    schedules: dict[str, list[str]]


def _key(objects: dict, name: str) -> str | None:
    low = name.lower()
    return next((k for k in objects if k.lower() == low), None)


def _special_date(text: str, year: int, where: str) -> dt.date:
    s = " ".join(str(text).strip().lower().split())
    m = re.fullmatch(r"(\d{1,2})/(\d{1,2})", s)
    if m:
        return dt.date(year, int(m.group(1)), int(m.group(2)))
    m = re.fullmatch(r"([a-z]+)\s+(\d{1,2})", s) or re.fullmatch(r"(\d{1,2})\s+([a-z]+)", s)
    if m:
        month, day = (m.group(1), m.group(2)) if m.group(1).isalpha() else (m.group(2), m.group(1))
        if month in _MONTHS:
            return dt.date(year, _MONTHS[month], int(day))
    m = re.fullmatch(r"(\w+)\s+([a-z]+)\s+in\s+([a-z]+)", s)
    if m and m.group(2) in _DAYS and m.group(3) in _MONTHS:
        month, weekday = _MONTHS[m.group(3)], _DAYS.index(m.group(2))
        days = [
            d for d in range(1, calendar.monthrange(year, month)[1] + 1) if dt.date(year, month, d).weekday() == weekday
        ]
        if m.group(1) == "last":
            return dt.date(year, month, days[-1])
        if m.group(1) in _ORDINAL and _ORDINAL[m.group(1)] <= len(days):
            return dt.date(year, month, days[_ORDINAL[m.group(1)] - 1])
    raise ModelError(
        f"{where}: start date '{text}' is not a date EnergyPlus accepts "
        "(e.g. 'July 4', '7/4', '1st Monday in September')"
    )


def holidays(epjson: dict, years: Sequence[int], source: str = "the model") -> set[dt.date]:
    """The dates of the model's ``RunPeriodControl:SpecialDays`` of type ``Holiday`` in ``years``."""
    out: set[dt.date] = set()
    for name, obj in epjson.get("RunPeriodControl:SpecialDays", {}).items():
        if str(obj.get("special_day_type", "Holiday")).lower() != "holiday":
            continue
        for year in years:
            first = _special_date(obj.get("start_date", ""), year, f"{source}: RunPeriodControl:SpecialDays '{name}'")
            out.update(first + dt.timedelta(days=k) for k in range(int(obj.get("duration", 1) or 1)))
    return out


def _parse_compact(name: str, obj: dict, where: str) -> list[tuple[tuple[int, int], list[tuple[set[str], list]]]]:
    """``[(through (month, day), [(day types, [(until minute, value)])])]`` of a ``Schedule:Compact``."""
    fields = [f.get("field") for f in obj.get("data", [])]
    out: list = []
    i = 0
    while i < len(fields):
        f = fields[i]
        text = str(f).strip()
        low = text.lower()
        if low.startswith("through:"):
            m = re.fullmatch(r"through:\s*(\d{1,2})/(\d{1,2})", low)
            if not m:
                raise ModelError(f"{where}: field {i + 1} '{text}': expected 'Through: MM/DD'")
            out.append(((int(m.group(1)), int(m.group(2))), []))
        elif low.startswith("for:"):
            if not out:
                raise ModelError(f"{where}: field {i + 1} '{text}' comes before any 'Through:'")
            kinds = set(low[4:].replace(",", " ").split())
            out[-1][1].append((kinds, []))
        elif low.startswith("interpolate:"):
            if low.split(":", 1)[1].strip() != "no":
                raise ModelError(
                    f"{where}: field {i + 1} '{text}': only 'Interpolate: No' schedules are evaluated; trend an "
                    "occupancy point instead"
                )
        elif low.startswith("until:"):
            m = re.fullmatch(r"until:\s*(\d{1,2}):(\d{2})", low)
            if not m or not out or not out[-1][1] or i + 1 >= len(fields):
                raise ModelError(
                    f"{where}: field {i + 1} '{text}': expected 'Until: HH:MM' after a 'For:', then a value"
                )
            try:
                value = float(fields[i + 1])
            except (TypeError, ValueError):
                raise ModelError(f"{where}: field {i + 2} '{fields[i + 1]}': expected a number") from None
            out[-1][1][-1][1].append((int(m.group(1)) * 60 + int(m.group(2)), value))
            i += 1
        else:
            raise ModelError(f"{where}: field {i + 1} '{text}': expected Through:, For:, Interpolate: or Until:")
        i += 1
    return out


def _day_type(day: dt.date, holiday_dates: set[dt.date]) -> str:
    return "holiday" if day in holiday_dates else _DAYS[day.weekday()]


def _matches(kinds: set[str], day_type: str) -> bool:
    if "alldays" in kinds:
        return True
    if day_type == "holiday":
        return bool(kinds & {"holiday", "holidays"})
    weekday = _DAYS.index(day_type) < 5
    return day_type in kinds or (weekday and "weekdays" in kinds) or (not weekday and "weekends" in kinds)


def schedule_values(epjson: dict, name: str, stamps: pd.DatetimeIndex, *, source: str = "the model") -> np.ndarray:
    """Values ``[K]`` of the schedule ``name`` in the 15-minute steps starting at ``stamps`` (the value in
    effect at each step's start: that of the interval holding the zone timestep ending there).

    Raises
    ------
    ModelError
        The schedule is missing, of a type not evaluated here, or malformed (naming the object and field).
    """
    const = epjson.get("Schedule:Constant", {})
    key = _key(const, name)
    if key is not None:
        return np.full(len(stamps), float(const[key].get("hourly_value", 0.0)))
    compact = epjson.get("Schedule:Compact", {})
    key = _key(compact, name)
    if key is None:
        kinds = [t for t in epjson if t.startswith("Schedule:") and _key(epjson[t], name) is not None]
        raise ModelError(
            f"{source}: schedule '{name}' is "
            + (f"a {kinds[0]}, which bsel does not evaluate" if kinds else "not in the model")
            + " (Schedule:Compact and Schedule:Constant are): trend an occupancy point instead"
        )
    where = f"{source}: Schedule:Compact '{key}'"
    periods = _parse_compact(key, compact[key], where)
    stamps = pd.DatetimeIndex(stamps)
    ends = stamps  # the state at a step's start: the value of the zone timestep that ends there
    holiday_dates = holidays(epjson, sorted({s.year for s in stamps}), source)
    out = np.empty(len(stamps))
    for j, end in enumerate(ends):
        day = (end - pd.Timedelta(minutes=1)).date()
        minute = (end - pd.Timestamp(day)).total_seconds() / 60  # in (0, 1440]
        period = next((rules for (mo, d), rules in periods if (day.month, day.day) <= (mo, d)), None)
        if period is None:
            raise ModelError(f"{where}: no 'Through:' covers {day:%m/%d}")
        day_type = _day_type(day, holiday_dates)
        rules = next((r for kinds, r in period if _matches(kinds, day_type)), None)
        if rules is None:
            rules = next((r for kinds, r in period if "allotherdays" in kinds), None)
        if rules is None:
            raise ModelError(f"{where}: no 'For:' covers {day:%Y-%m-%d} (a {day_type})")
        value = next((v for until, v in rules if minute <= until), None)
        if value is None:
            raise ModelError(f"{where}: the 'For:' of {day_type}s does not reach 'Until: 24:00'")
        out[j] = value
    return out


def _people_count_positive(obj: dict) -> bool:
    method = str(obj.get("number_of_people_calculation_method", "People")).lower()
    field = {
        "people": "number_of_people",
        "people/area": "people_per_floor_area",
        "area/person": "floor_area_per_person",
    }
    value = obj.get(field.get(method, "number_of_people"), 0)
    try:
        return float(value or 0) > 0
    except (TypeError, ValueError):
        return True  # autosized or computed: assume people, the schedule decides


def zone_occupancy(model, stamps: pd.DatetimeIndex) -> ZoneOccupancy:
    """Occupancy ``[K, Z]`` of the model's zones in the 15-minute steps starting at ``stamps`` (standard time).

    Raises
    ------
    ModelError
        A ``People`` schedule cannot be evaluated (:func:`schedule_values`).
    """
    epjson = model.copy_epjson()
    source = model.source.name
    zone_lists = {
        n.lower(): [z["zone_name"] for z in zl.get("zones", [])] for n, zl in epjson.get("ZoneList", {}).items()
    }
    by_zone: dict[str, list[str]] = {z.lower(): [] for z in model.zone_names}
    for obj in epjson.get("People", {}).values():
        target = obj.get("zone_or_zonelist_or_space_or_spacelist_name") or obj.get("zone_or_zonelist_name", "")
        if not _people_count_positive(obj):
            continue
        for zone in zone_lists.get(str(target).lower(), [target]):
            if str(zone).lower() in by_zone:
                by_zone[str(zone).lower()].append(obj.get("number_of_people_schedule_name", ""))
    cache: dict[str, np.ndarray] = {}
    occupied = np.zeros((len(stamps), len(model.zone_names)))
    schedules: dict[str, list[str]] = {}
    for zi, zone in enumerate(model.zone_names):
        names = by_zone[zone.lower()]
        schedules[zone] = names
        for name in names:
            if name not in cache:
                cache[name] = schedule_values(epjson, name, stamps, source=source)
            occupied[:, zi] = np.maximum(occupied[:, zi], (cache[name] > 0).astype(float))
    return ZoneOccupancy(occupied, schedules)
