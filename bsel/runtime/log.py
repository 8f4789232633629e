"""The runtime's own records, in a log folder: what it read, what it wrote, and the step log in bsel's format.

- ``log.csv``: one row per (step, zone) in the bsel log format (``docs/LOG_FORMAT.md``): the state read at the
  start of the step, and, once the next step's readings arrive, the fraction in effect and the energies of the
  step (the building's log points), so the file is the next selection's input. The log columns the building
  does not publish at the first step are left out (a missing required column is named in ``events.csv``, and
  ``bsel logs check`` reports it); a cell whose point was missing or unusable in that step is blank. Columns of
  the runtime's own start with ``x_``: ``x_mode`` (``live``/``shadow``), ``x_command`` (``write``, ``release``,
  ``would-write`` in shadow, ``building`` when the building's controller keeps the zone), ``x_setpoint`` (the value
  written or that would be written), ``x_policy_action`` (the policy's own output), ``x_policy_id`` and
  ``x_notes`` (what limited the value, why the zone went back).
- ``reads.csv``: every point read, each step: ``timestamp,point,value,measured`` (blank when missing).
- ``events.csv``: ``timestamp,zone,event,value,detail``: start, every write and release, hand-backs and
  takeovers, heartbeats, transport failures, stop.

The step row of the last step is never completed (its energies would come with the step after it) and is left out.
"""

from __future__ import annotations

import csv
import datetime as dt
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from bsel.runtime.points import LOG_POINTS, LOG_REQUIRED, STATE_NAMES

__all__ = ["LOG_FILE", "EVENTS_FILE", "READS_FILE", "RUNTIME_COLUMNS", "RuntimeLog"]

LOG_FILE = "log.csv"
READS_FILE = "reads.csv"
EVENTS_FILE = "events.csv"
#: The runtime's own columns of ``log.csv`` (the log format keeps ``x_`` columns as text).
RUNTIME_COLUMNS: tuple[str, ...] = ("x_mode", "x_command", "x_setpoint", "x_policy_action", "x_policy_id", "x_notes")


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        if not math.isfinite(value):
            return ""
        return repr(value)
    return str(value)


class RuntimeLog:
    """Appends the runtime's three files in ``folder`` (created if needed); rows are flushed as written."""

    def __init__(self, folder: str | os.PathLike[str]):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._files: dict[str, Any] = {}
        self._writers: dict[str, Any] = {}
        self.columns: list[str] | None = None
        self.absent: list[str] = []

    def _writer(self, name: str, header: Sequence[str]):
        if name not in self._writers:
            path = self.folder / name
            fresh = not path.exists() or path.stat().st_size == 0
            f = open(path, "a", encoding="utf-8", newline="")  # noqa: SIM115 - kept open for the run
            w = csv.writer(f, lineterminator="\n")
            if fresh:
                w.writerow(header)
            self._files[name], self._writers[name] = f, w
        return self._writers[name]

    def _flush(self, name: str) -> None:
        self._files[name].flush()

    def event(self, now: dt.datetime, zone: str, event: str, value: float | None = None, detail: str = "") -> None:
        """One line of ``events.csv``."""
        w = self._writer(EVENTS_FILE, ["timestamp", "zone", "event", "value", "detail"])
        w.writerow([f"{now:%Y-%m-%d %H:%M:%S}", zone, event, _cell(value), detail])
        self._flush(EVENTS_FILE)

    def reads(self, now: dt.datetime, readings: Mapping[str, Any]) -> None:
        """Every reading of a step (``None``: missing)."""
        w = self._writer(READS_FILE, ["timestamp", "point", "value", "measured"])
        for name, r in readings.items():
            if r is None:
                w.writerow([f"{now:%Y-%m-%d %H:%M:%S}", name, "", ""])
            else:
                measured = f"{r.timestamp:%Y-%m-%d %H:%M:%S}"
                w.writerow([f"{now:%Y-%m-%d %H:%M:%S}", name, _cell(float(r.value)), measured])
        self._flush(READS_FILE)

    def choose_columns(self, available: Sequence[str]) -> list[str]:
        """Fix the columns of ``log.csv`` from the log points available at the first step (once); returns the
        required log columns that are absent."""
        if self.columns is None:
            path = self.folder / LOG_FILE
            existing = []
            if path.exists() and path.stat().st_size > 0:  # a restart appends under the header already there
                with open(path, encoding="utf-8", newline="") as f:
                    existing = next(csv.reader(f), [])
            if existing:
                have = [p for p in LOG_POINTS if p in existing]
                self.columns = existing
            else:
                have = [p for p in LOG_POINTS if p in set(available)]
                self.columns = ["timestamp", "zone", *STATE_NAMES, *have, *RUNTIME_COLUMNS]
            self.absent = [p for p in LOG_REQUIRED if p not in have]
        return self.absent

    def row(self, values: Mapping[str, Any]) -> None:
        """One (step, zone) row of ``log.csv``; columns not in ``values`` are blank."""
        assert self.columns is not None, "choose_columns first"
        w = self._writer(LOG_FILE, self.columns)
        w.writerow([_cell(values.get(c)) for c in self.columns])
        self._flush(LOG_FILE)

    def close(self) -> None:
        for f in self._files.values():
            f.close()
        self._files.clear()
        self._writers.clear()
