"""The runtime's safety rules: which inputs are usable, and what setpoint may be written.

Every step, for every zone (:func:`check_inputs`):

- an input that is **missing**, **stale** (measured more than ``stale_after_steps`` steps before now, or later
  than now by more than ``future_tolerance_s``: a clock problem), **frozen** (a sensor of :data:`FROZEN_CHECKED`
  whose value has not changed for more than ``frozen_after_steps`` steps: a BACnet reading is stamped when it is
  read, so a dead sensor or a device serving a cached value is never stale by its time, only by its value) or
  **out of range** (outside the log format's physical range, not finite, a flag that is not 0/1) makes the zone go
  back to the building's controller;

and for a zone whose inputs are good, the policy's action becomes the setpoint (:func:`limit_setpoint`):

- clamped to the box's limits (``box_limits``, default 0-1) and to the validated range of the package (the
  manifest's action range, 0.1-1);
- changed by at most ``max_step_change`` from the runtime's previous setpoint of the zone (the first setpoint
  after taking a zone is not rate-limited: it is the step the validated run also made from the building's own
  value);
- never below the zone's ventilation floor (the manifest's ``floor``, or the building's own minimum of the step
  where that is higher; for a zone whose manifest gives none, a scheduled minimum, the building's own minimum),
  even when that means a larger step than the rate limit.

A zone whose floor is above its upper limit cannot be controlled safely and is handed back.
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from bsel.errors import InputError
from bsel.runtime.points import Reading, range_problem

__all__ = ["FROZEN_CHECKED", "SafetyConfig", "ValueWatch", "check_inputs", "limit_setpoint"]

#: The points whose value a working sensor keeps changing (a measured temperature or humidity, read to a tenth):
#: the frozen-value rule applies to them only. Flags, setpoints, the solar irradiance (0 all night) and the
#: building's own minimum may rightly hold a value for hours.
FROZEN_CHECKED: frozenset[str] = frozenset({"outdoor_temp_c", "zone_temp_c", "zone_rh_pct"})


@dataclass(frozen=True)
class SafetyConfig:
    """The runtime's safety limits (docs/DEPLOY.md, "Safety rules").

    Attributes
    ----------
    stale_after_steps : a reading measured more than this many steps before now is stale (default 1: a value of
        the previous step is still used, one older hands the zone back).
    frozen_after_steps : a point of :data:`FROZEN_CHECKED` whose value has not changed for more than this many
        steps (since the measurement time of its first reading with that value) is frozen and hands its zone back
        (default 16: four hours of 15-minute steps); ``None`` turns the rule off.
    max_step_change : largest change of a zone's setpoint between two consecutive steps (fraction of the
        maximum flow per step; default 0.1).
    resume_after_steps : after a hand-back for bad inputs, the number of consecutive steps with good inputs
        before the runtime takes the zone again (default 4, an hour of 15-minute steps). A zone handed back for
        a policy error stays with the building's controller until the runtime is restarted.
    future_tolerance_s : a reading time later than now by more than this (seconds) is refused (default 60).
    box_limits : per zone ``(low, high)``: the VAV box's own limits of the minimum fraction (default 0-1).
    """

    stale_after_steps: float = 1.0
    frozen_after_steps: float | None = 16.0
    max_step_change: float = 0.1
    resume_after_steps: int = 4
    future_tolerance_s: float = 60.0
    box_limits: Mapping[str, tuple[float, float]] = field(default_factory=dict)

    def __post_init__(self):
        if not self.stale_after_steps > 0:
            raise InputError(f"stale_after_steps must be > 0, got {self.stale_after_steps}")
        if self.frozen_after_steps is not None and not self.frozen_after_steps > 0:
            raise InputError(f"frozen_after_steps must be > 0 (or None: off), got {self.frozen_after_steps}")
        if not 0.0 < self.max_step_change <= 1.0:
            raise InputError(f"max_step_change must be in (0, 1], got {self.max_step_change}")
        if self.resume_after_steps < 1:
            raise InputError(f"resume_after_steps must be >= 1, got {self.resume_after_steps}")
        if not self.future_tolerance_s >= 0:
            raise InputError(f"future_tolerance_s must be >= 0, got {self.future_tolerance_s}")
        for zone, (low, high) in self.box_limits.items():
            if not 0.0 <= low < high <= 1.0:
                raise InputError(f"box_limits of zone {zone!r}: expected 0 <= low < high <= 1, got ({low}, {high})")

    def limits(self, zone: str) -> tuple[float, float]:
        """The box limits of ``zone`` (default ``(0, 1)``); zones are matched without case."""
        for name, lim in self.box_limits.items():
            if name.lower() == zone.lower():
                return float(lim[0]), float(lim[1])
        return 0.0, 1.0


class ValueWatch:
    """Since when each point has held its value: the runtime feeds it every step's readings
    (:meth:`update`) and :func:`check_inputs` judges the frozen-value rule on what it returns."""

    def __init__(self) -> None:
        self._since: dict[str, tuple[float, dt.datetime]] = {}

    def update(self, readings: Mapping[str, Reading | None], now: dt.datetime) -> dict[str, tuple[float, str]]:
        """Point name -> ``(seconds, since)``: how long before ``now`` its current value was first measured (a
        missing or non-finite reading forgets the point) and that time as text."""
        out: dict[str, tuple[float, str]] = {}
        for name, reading in readings.items():
            if reading is None or not math.isfinite(float(reading.value)):
                self._since.pop(name, None)
                continue
            kept = self._since.get(name)
            if kept is None or kept[0] != float(reading.value):
                kept = self._since[name] = (float(reading.value), reading.timestamp)
            out[name] = ((now - kept[1]).total_seconds(), f"{kept[1]:%Y-%m-%d %H:%M:%S}")
        return out


def check_inputs(
    readings: Mapping[str, Reading | None],
    now: dt.datetime,
    interval_s: float,
    config: SafetyConfig,
    reasons: Mapping[str, str] | None = None,
    held: Mapping[str, tuple[float, str]] | None = None,
) -> tuple[dict[str, float], list[str]]:
    """The usable values of ``readings`` (point name -> reading or ``None`` when the point is missing) and the
    problems found (one sentence per point: missing, stale, from the future, frozen, out of range); ``reasons``
    (point name -> the transport's explanation) completes the sentence of a missing point; ``held`` (from
    :meth:`ValueWatch.update`) is how long each point has held its value, for the frozen-value rule."""
    values: dict[str, float] = {}
    problems: list[str] = []
    max_age = config.stale_after_steps * interval_s
    max_held = None if config.frozen_after_steps is None else config.frozen_after_steps * interval_s
    for name, reading in readings.items():
        short = name.rsplit("/", 1)[-1]
        if reading is None:
            why = (reasons or {}).get(name)
            problems.append(f"{name}: missing ({why})" if why else f"{name}: missing")
            continue
        age = (now - reading.timestamp).total_seconds()
        if age > max_age:
            problems.append(f"{name}: stale (measured {reading.timestamp:%Y-%m-%d %H:%M:%S}, {age:g} s before now)")
            continue
        if -age > config.future_tolerance_s:
            problems.append(f"{name}: measured {-age:g} s after now ({reading.timestamp:%Y-%m-%d %H:%M:%S})")
            continue
        if max_held is not None and short in FROZEN_CHECKED and held and name in held and held[name][0] > max_held:
            seconds, since = held[name]
            problems.append(
                f"{name}: frozen (the value {float(reading.value):g} unchanged since {since}, {seconds:g} s)"
            )
            continue
        why = range_problem(short, float(reading.value))
        if why is not None:
            problems.append(f"{name}: out of range ({why})")
            continue
        values[name] = float(reading.value)
    return values, problems


def limit_setpoint(
    proposed: float,
    *,
    low: float,
    high: float,
    floor: float | None,
    last: float | None,
    max_step_change: float,
) -> tuple[float | None, list[str]]:
    """The setpoint to write for a policy's ``proposed`` action, and what limited it.

    Parameters
    ----------
    proposed : the policy's action (fraction).
    low, high : the zone's limits: the box's and the package's validated range together.
    floor : the ventilation floor of the step (``None``: none).
    last : the runtime's previous setpoint of the zone (``None``: the zone was just taken; no rate limit).
    max_step_change : the rate limit (fraction per step).

    Returns
    -------
    (value, notes) : ``value`` ``None`` when no safe setpoint exists (the floor is above ``high``: hand back);
        ``notes`` names each rule that changed the value (``"clamped"``, ``"rate-limited"``, ``"floor"``).
    """
    notes: list[str] = []
    if not math.isfinite(proposed):
        return None, [f"the policy's action {proposed!r} is not finite"]
    if floor is not None and floor > high + 1e-12:
        return None, [f"the ventilation floor {floor:g} is above the zone's upper limit {high:g}"]
    value = min(max(proposed, low), high)
    if value != proposed:
        notes.append("clamped")
    if last is not None:
        limited = min(max(value, last - max_step_change), last + max_step_change)
        if limited != value:
            notes.append("rate-limited")
            value = limited
    if floor is not None and value < floor:
        value = floor
        notes.append("floor")
    return value, notes
