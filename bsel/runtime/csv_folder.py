"""The CSV-folder transport: the building side and the runtime exchange three small files in one folder.

``points.csv`` (written by the building side, replaced whole: write a temporary file, then rename it)::

    point,value,timestamp
    site/outdoor_temp_c,4.2,2017-01-03 06:00:00
    Core_mid/zone_temp_c,20.9,2017-01-03 06:00:00
    ...

one row per point (:mod:`bsel.runtime.points` names them), its latest value and the time it was measured
(``YYYY-MM-DD HH:MM[:SS]``, local standard time).

``setpoints.csv`` (written by the runtime, replaced whole every step)::

    zone,command,value,timestamp
    Core_mid,write,0.5421,2017-01-03 06:00:00
    Perimeter_bot_ZN_1,release,,2017-01-03 06:00:00

per zone the runtime has commanded since it started, its latest command: ``write`` (apply ``value``) or
``release`` (the building's own controller has the zone; ``value`` empty). ``heartbeat.json`` (the runtime, every
step): its time, step count, mode and the zones it holds. Values are written with 17 significant digits, so a
setpoint read back is the float that was written.

:class:`CsvBuilding` is the building side's half (used by the rehearsal in a simulated building and in tests).
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from bsel.errors import InputError, TransportFailure
from bsel.runtime.points import Reading

__all__ = ["POINTS_FILE", "SETPOINTS_FILE", "HEARTBEAT_FILE", "CsvBuilding", "CsvFolderTransport"]

POINTS_FILE = "points.csv"
SETPOINTS_FILE = "setpoints.csv"
HEARTBEAT_FILE = "heartbeat.json"
_POINT_HEADER = ["point", "value", "timestamp"]
_SETPOINT_HEADER = ["zone", "command", "value", "timestamp"]
_TIME_FORMATS = ("%Y-%m-%d %H:%M:%S", "%Y-%m-%d %H:%M", "%Y-%m-%dT%H:%M:%S", "%Y-%m-%dT%H:%M")


def _stamp(t: dt.datetime) -> str:
    return t.strftime("%Y-%m-%d %H:%M:%S")


def _parse_time(text: str) -> dt.datetime | None:
    for fmt in _TIME_FORMATS:
        try:
            return dt.datetime.strptime(text.strip(), fmt)
        except ValueError:
            continue
    return None


def _replace(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (a reader sees the old file or the new one, never half of one)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_points(path: Path) -> tuple[dict[str, Reading], list[str]]:
    """The readings of a ``points.csv`` and the problems of its rows (a bad row's point counts as missing).

    Raises
    ------
    TransportFailure
        The file cannot be read or its header is not ``point,value,timestamp``.
    """
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise TransportFailure(f"{path}: the building side has not written the points file yet") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TransportFailure(f"{path}: cannot read the points file ({exc})") from exc
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or [c.strip() for c in rows[0]] != _POINT_HEADER:
        got = ",".join(rows[0]) if rows else "(empty file)"
        raise TransportFailure(f"{path}, line 1: expected the header {','.join(_POINT_HEADER)}, got {got!r}")
    out: dict[str, Reading] = {}
    problems: list[str] = []
    for line, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != 3:
            problems.append(f"{path.name}, line {line}: expected 3 fields, got {len(row)}")
            continue
        name, value, stamp = (c.strip() for c in row)
        try:
            number = float(value)
        except ValueError:
            problems.append(f"{path.name}, line {line}, column 'value': {value!r} is not a number")
            continue
        when = _parse_time(stamp)
        if when is None:
            problems.append(f"{path.name}, line {line}, column 'timestamp': {stamp!r} is not YYYY-MM-DD HH:MM[:SS]")
            continue
        if name in out:
            problems.append(f"{path.name}, line {line}: point {name!r} appears twice; neither is used")
            out[name] = Reading(math.nan, when)
            continue
        out[name] = Reading(number, when)
    return out, problems


class CsvFolderTransport:
    """The runtime's side of a CSV folder (module docstring).

    Parameters
    ----------
    folder : the shared folder (it must exist).
    """

    name = "csv"

    def __init__(self, folder: str | os.PathLike[str]):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise InputError(f"{self.folder}: the CSV folder does not exist")
        self._commands: dict[str, tuple[str, float | None, dt.datetime]] = {}
        #: problems of the last read's rows (bad rows, duplicates), for the runtime's event log
        self.problems: list[str] = []

    def read(self, names: Sequence[str], now: dt.datetime) -> dict[str, Reading | None]:
        readings, self.problems = read_points(self.folder / POINTS_FILE)
        return {n: readings.get(n) for n in names}

    def write(self, zone: str, value: float, now: dt.datetime) -> None:
        self._commands[zone] = ("write", float(value), now)

    def release(self, zone: str, now: dt.datetime) -> None:
        self._commands[zone] = ("release", None, now)

    def flush(self, now: dt.datetime) -> None:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(_SETPOINT_HEADER)
        for zone, (command, value, when) in self._commands.items():
            w.writerow([zone, command, "" if value is None else repr(value), _stamp(when)])
        try:
            _replace(self.folder / SETPOINTS_FILE, buf.getvalue())
        except OSError as exc:
            raise TransportFailure(f"{self.folder / SETPOINTS_FILE}: cannot write the setpoints ({exc})") from exc

    def heartbeat(self, now: dt.datetime, status: Mapping[str, Any]) -> None:
        try:
            _replace(self.folder / HEARTBEAT_FILE, json.dumps({"timestamp": _stamp(now), **status}) + "\n")
        except OSError as exc:
            raise TransportFailure(f"{self.folder / HEARTBEAT_FILE}: cannot write the heartbeat ({exc})") from exc

    def close(self) -> None:
        return None


class CsvBuilding:
    """The building side of a CSV folder: publishes point values, reads the runtime's commands.

    A point keeps its last published value and time until it is published again, so a point left out of a
    :meth:`publish` looks frozen to the runtime (its timestamp stops advancing).
    """

    def __init__(self, folder: str | os.PathLike[str]):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._points: dict[str, tuple[float, dt.datetime]] = {}

    def publish(self, values: Mapping[str, float], timestamp: dt.datetime) -> None:
        """Set ``values`` (point name -> value) as measured at ``timestamp`` and rewrite ``points.csv``."""
        for name, value in values.items():
            self._points[name] = (float(value), timestamp)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(_POINT_HEADER)
        for name, (value, when) in self._points.items():
            w.writerow([name, repr(value), _stamp(when)])
        _replace(self.folder / POINTS_FILE, buf.getvalue())

    def commands(self) -> dict[str, float | None]:
        """Per zone the runtime's latest command: the setpoint, or ``None`` for a release."""
        path = self.folder / SETPOINTS_FILE
        if not path.exists():
            return {}
        rows = list(csv.DictReader(io.StringIO(path.read_text(encoding="utf-8"))))
        return {r["zone"]: (float(r["value"]) if r["command"] == "write" else None) for r in rows}

    def heartbeat(self) -> dict[str, Any] | None:
        """The runtime's last heartbeat (``None`` before the first)."""
        path = self.folder / HEARTBEAT_FILE
        return json.loads(path.read_text(encoding="utf-8")) if path.exists() else None
