"""Reading BMS trend exports in their three layouts into per-point sample series in local standard time.

Layouts (detected from the header, ``docs/IMPORT.md``):

- **wide**: a timestamp column, then one column per point (``timestamp,AHU-1/VAV-2-14/ZN-T,...``); a blank cell
  is "no sample at that time" (points sampled at different times share one file);
- **long**: columns ``point,timestamp,value`` and optionally ``unit``, one row per sample;
- **one file per point**: ``timestamp,value``; the point is the file name without its extension.

Timestamps are ISO 8601 (``2017-03-12 03:05``, ``2017-03-12T03:05:00-07:00``) or ``MM/DD/YYYY HH:MM``. With a
UTC offset they are exact; without one they are local time of the given IANA time zone with its daylight-saving
shifts, and a time in the repeated hour of the autumn shift (or in the skipped hour of spring) is an error, since
it cannot be placed. Every time is returned in local *standard* time (the zone's offset without DST), the time of
the bsel log format.
"""

from __future__ import annotations

import datetime as dt
import io
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import numpy as np
import pandas as pd

from bsel.logs.errors import MAX_ISSUES_PER_CHECK, LogIssue, TrendImportError

__all__ = ["FLAG_WORDS", "PointSeries", "read_trends", "standard_offset"]

#: Words accepted as 0/1 in value cells (compared lower-case), as BMS export binary points.
FLAG_WORDS: dict[str, float] = {"on": 1.0, "off": 0.0, "true": 1.0, "false": 0.0, "active": 1.0, "inactive": 0.0}
_OFFSET = re.compile(r"(?:Z|[+-]\d\d:?\d\d)$")


@dataclass(frozen=True, eq=False)
class PointSeries:
    """The samples of one trend point, in time order.

    Attributes
    ----------
    point : the point name, as in the export.
    times : datetime64[ns] array ``(N,)``, local standard time of each sample.
    values : float64 array ``(N,)``, in the export's unit.
    unit : the unit the export states (the ``unit`` column of a long file), or ``None``.
    files : float array of the file each sample came from (names), object ``(N,)``.
    lines : int64 array ``(N,)``, the CSV line of each sample (header = line 1).
    """

    point: str
    times: np.ndarray
    values: np.ndarray
    unit: str | None
    files: np.ndarray
    lines: np.ndarray

    def where(self, i: int) -> tuple[str, int]:
        """File and line of sample ``i``."""
        return str(self.files[i]), int(self.lines[i])


def standard_offset(tz: ZoneInfo, year: int) -> dt.timedelta:
    """The zone's UTC offset without daylight saving (its standard time), for ``year``."""
    probe = dt.datetime(year, 1, 1, 12, tzinfo=tz)
    return probe.utcoffset() - (probe.dst() or dt.timedelta(0))


class _Issues:
    def __init__(self) -> None:
        self.items: list[LogIssue] = []
        self.counts: dict[tuple, int] = {}
        self.n = 0

    def add(self, file: str, line: int | None, column: str | None, message: str, kind: str = "") -> None:
        self.n += 1
        key = (file, column, kind)
        self.counts[key] = self.counts.get(key, 0) + 1
        if self.counts[key] <= MAX_ISSUES_PER_CHECK:
            self.items.append(LogIssue(file, line, column, message))

    def raise_if_any(self) -> None:
        if self.items:
            raise TrendImportError(self.items, self.n)


def read_trends(sources: Sequence, timezone: str, *, names: Sequence[str] | None = None) -> dict[str, PointSeries]:
    """Read trend export files (paths, or bytes / buffers with ``names``) into one series per point.

    Parameters
    ----------
    sources : the files; several may hold different points, or consecutive periods of the same points.
    timezone : IANA time zone of timestamps without a UTC offset (e.g. ``"America/Los_Angeles"``).
    names : display names of ``sources`` (default: file names).

    Raises
    ------
    TrendImportError
        Naming file, line and column: an unreadable or non-numeric value, an unreadable timestamp, a local time
        in the repeated or skipped hour of a DST shift, timestamps going backwards or repeated within a point,
        a point whose periods in two files overlap.
    """
    try:
        tz = ZoneInfo(timezone)
    except (ZoneInfoNotFoundError, ValueError) as exc:
        raise TrendImportError(
            [LogIssue("<import>", None, "timezone", f"'{timezone}' is not an IANA time zone")]
        ) from exc
    issues = _Issues()
    pieces: dict[str, list[PointSeries]] = {}
    for k, src in enumerate(sources):
        name = names[k] if names else None
        text, fname = _text(src, name)
        for series in _read_one(text, fname, tz, issues):
            pieces.setdefault(series.point, []).append(series)
    issues.raise_if_any()
    out: dict[str, PointSeries] = {}
    for point, parts in pieces.items():
        parts.sort(key=lambda s: s.times[0] if len(s.times) else np.datetime64("NaT"))
        for a, b in zip(parts, parts[1:], strict=False):
            if len(a.times) and len(b.times) and b.times[0] <= a.times[-1]:
                f, line = b.where(0)
                issues.add(
                    f, line, point, f"point '{point}' overlaps its samples in {a.files[0]} (up to line {a.lines[-1]})"
                )
        units = {p.unit for p in parts if p.unit}
        out[point] = PointSeries(
            point,
            np.concatenate([p.times for p in parts]),
            np.concatenate([p.values for p in parts]),
            units.pop() if len(units) == 1 else None,
            np.concatenate([p.files for p in parts]),
            np.concatenate([p.lines for p in parts]),
        )
    issues.raise_if_any()
    return out


def _read_one(text: str, fname: str, tz: ZoneInfo, issues: _Issues) -> list[PointSeries]:
    try:
        frame = pd.read_csv(io.StringIO(text), dtype=str, keep_default_na=False, skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        issues.add(fname, None, None, f"not a CSV file pandas can read ({exc})")
        return []
    cols = [str(c).strip() for c in frame.columns]
    frame.columns = cols
    lower = {c.lower(): c for c in cols}
    lines = np.arange(2, len(frame) + 2, dtype=np.int64)
    if {"point", "timestamp", "value"} <= set(lower):  # long
        times = _times(frame[lower["timestamp"]], lines, fname, lower["timestamp"], tz, issues)
        out = []
        for point, idx in frame.groupby(lower["point"], sort=False).indices.items():
            units = frame[lower["unit"]].iloc[idx].unique() if "unit" in lower else []
            if len(units) > 1:
                issues.add(fname, int(lines[idx[0]]), "unit", f"point '{point}' has several units: {', '.join(units)}")
            values = _values(frame[lower["value"]].iloc[idx], lines[idx], fname, "value", issues)
            out.append(_series(point, times[idx], values, units[0] if len(units) else None, fname, lines[idx], issues))
        return [s for s in out if s is not None]
    if len(cols) < 2:
        issues.add(
            fname, 1, None, "expected a timestamp column and at least one point column (or point,timestamp,value)"
        )
        return []
    times = _times(frame[cols[0]], lines, fname, cols[0], tz, issues)
    points = cols[1:]
    if points == ["value"] or [p.lower() for p in points] == ["value"]:
        points_named = {points[0]: Path(fname).stem}
    else:
        points_named = {p: p for p in points}
    out = []
    for col, point in points_named.items():
        cells = frame[col]
        keep = (cells.str.strip() != "").to_numpy()
        values = _values(cells[keep], lines[keep], fname, col, issues)
        series = _series(point, times[keep], values, None, fname, lines[keep], issues)
        if series is not None:
            out.append(series)
    return out


def _series(point, times, values, unit, fname, lines, issues) -> PointSeries | None:
    ok = ~np.isnat(times)
    if len(times) and ok.all():
        step = np.diff(times)
        for j in np.flatnonzero(step <= np.timedelta64(0))[:MAX_ISSUES_PER_CHECK]:
            kind = "goes backwards" if step[j] < np.timedelta64(0) else "is repeated"
            issues.add(
                fname,
                int(lines[j + 1]),
                "timestamp",
                f"point '{point}': the time {pd.Timestamp(times[j + 1]):%Y-%m-%d %H:%M} (standard time) {kind} after "
                f"{pd.Timestamp(times[j]):%Y-%m-%d %H:%M} on line {int(lines[j])}; samples must be in time order",
                kind="order",
            )
    if not len(times):
        return None
    return PointSeries(point, times, values, unit, np.full(len(times), fname, dtype=object), lines)


def _values(cells: pd.Series, lines: np.ndarray, fname: str, column: str, issues: _Issues) -> np.ndarray:
    text = cells.str.strip()
    values = pd.to_numeric(text, errors="coerce").to_numpy(dtype=np.float64, copy=True)
    bad = ~np.isfinite(values)
    if bad.any():
        words = text[bad].str.lower().map(FLAG_WORDS)
        values[bad] = words.to_numpy(dtype=np.float64)
        for j in np.flatnonzero(~np.isfinite(values)):
            issues.add(
                fname,
                int(lines[j]),
                column,
                f"'{text.iloc[j]}' is not a number (use '.' as the decimal point; on/off flags as 1/0 or on/off)",
                kind="value",
            )
    return values


def _times(cells: pd.Series, lines, fname, column, tz: ZoneInfo, issues: _Issues) -> np.ndarray:
    """Timestamps as datetime64[ns] in local standard time; NaT where unreadable (reported)."""
    text = cells.str.strip()
    has_offset = text.str.contains(_OFFSET)
    out = np.full(len(text), np.datetime64("NaT"), dtype="datetime64[ns]")
    if has_offset.any() and not has_offset.all():
        j = int(np.flatnonzero(~has_offset.to_numpy() if has_offset.iloc[0] else has_offset.to_numpy())[0])
        issues.add(fname, int(lines[j]), column, "some timestamps have a UTC offset and some do not; use one form")
        return out
    parsed = pd.to_datetime(text, format="ISO8601", errors="coerce", utc=bool(has_offset.any()))
    us = pd.to_datetime(text, format="%m/%d/%Y %H:%M", errors="coerce")
    if not has_offset.any():
        parsed = parsed.fillna(us)
    bad = parsed.isna().to_numpy()
    for j in np.flatnonzero(bad):
        issues.add(
            fname,
            int(lines[j]),
            column,
            f"'{text.iloc[j]}' is not a timestamp (expected ISO 8601 such as 2017-03-12 03:05 or "
            "2017-03-12T03:05-07:00, or MM/DD/YYYY HH:MM)",
            kind="time",
        )
    if bad.all():
        return out
    year = int(parsed[~bad].iloc[0].year)
    std = pd.Timedelta(standard_offset(tz, year))
    if has_offset.any():
        utc = parsed.dt.tz_convert("UTC").dt.tz_localize(None)
    else:
        local = parsed.dt.tz_localize(tz.key, ambiguous="NaT", nonexistent="NaT")
        skipped = parsed.dt.tz_localize(tz.key, ambiguous="NaT", nonexistent="shift_forward")
        for j in np.flatnonzero(local.isna().to_numpy() & ~bad):
            t = parsed.iloc[j]
            if pd.isna(skipped.iloc[j]):
                why = (
                    f"{t:%Y-%m-%d %H:%M} falls in the hour {tz.key} repeats when daylight saving time ends; without a "
                    "UTC offset it could be either: export with offsets (e.g. 2017-11-05T01:30-07:00) or in "
                    "standard time"
                )
            else:
                why = (
                    f"{t:%Y-%m-%d %H:%M} does not exist in {tz.key} (the hour skipped when daylight saving time starts)"
                )
            issues.add(fname, int(lines[j]), column, why, kind="dst")
        utc = local.dt.tz_convert("UTC").dt.tz_localize(None)
    out = (utc + std).to_numpy(dtype="datetime64[ns]")
    return out


def _text(src, name: str | None) -> tuple[str, str]:
    if isinstance(src, (str, Path)):
        path = Path(src)
        data = path.read_bytes()
        fname = name or path.name
    elif isinstance(src, (bytes, bytearray, memoryview)):
        data, fname = bytes(src), name or "<export>"
    else:
        data = src.read()
        fname = Path(str(name or getattr(src, "name", "<export>"))).name
        if isinstance(data, str):
            return data, fname
    try:
        return data.decode("utf-8-sig"), fname
    except UnicodeDecodeError as exc:
        raise TrendImportError(
            [LogIssue(fname, None, None, f"not UTF-8 text ({exc}); export the trend as CSV UTF-8")]
        ) from exc
