"""Errors of the log loader: one :class:`LogIssue` per problem, gathered in a :class:`LogValidationError`.

An issue names the file, the 1-based CSV line (the header is line 1, so the first data row is line 2) and
the column where that applies, and says what is wrong in words an engineer can act on::

    sample.csv, line 17, column 'zone_rh_pct': 104.2 is above the maximum 100 (%)
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from bsel.errors import InputError

#: How many issues a :class:`LogValidationError` lists in its message (the rest: "... and N more").
SHOWN_ISSUES = 20
#: How many issues of one check (one kind, one column) the loader records before it only counts them.
MAX_ISSUES_PER_CHECK = 100
#: How many issues a :class:`LogValidationError` keeps in :attr:`LogValidationError.issues` at most.
MAX_ISSUES = 1000

__all__ = [
    "LogIssue",
    "LogValidationError",
    "MAX_ISSUES",
    "MAX_ISSUES_PER_CHECK",
    "SHOWN_ISSUES",
    "TrendImportError",
    "UnknownZoneError",
]


@dataclass(frozen=True)
class LogIssue:
    """One problem found in a log file.

    Attributes
    ----------
    file : name of the file (or of the uploaded buffer) the problem is in.
    row : 1-based CSV line number, the header being line 1 (``None``: the problem concerns the whole file).
    column : the column concerned (``None``: the whole row or file).
    message : what is wrong, without the location prefix.
    """

    file: str
    row: int | None
    column: str | None
    message: str

    def __str__(self) -> str:
        where = [self.file]
        if self.row is not None:
            where.append(f"line {self.row}")
        if self.column is not None:
            where.append(f"column '{self.column}'")
        return f"{', '.join(where)}: {self.message}"


class LogValidationError(InputError):
    """A log file (or a set of them) does not follow the log format of :mod:`bsel.logs.schema`.

    Parameters
    ----------
    issues : the problems found, in reading order; at most :data:`MAX_ISSUES` are kept.
    n_issues : how many problems were found in all, including those not recorded (default: ``len(issues)``).

    Attributes
    ----------
    issues : list of :class:`LogIssue`, the recorded problems.
    n_issues : int, how many problems were found in all (``>= len(issues)``).
    """

    def __init__(self, issues: Iterable[LogIssue], n_issues: int | None = None) -> None:
        all_issues = list(issues)
        self.issues: list[LogIssue] = all_issues[:MAX_ISSUES]
        self.n_issues: int = max(len(all_issues), n_issues or 0)
        super().__init__(self._format())

    def _format(self) -> str:
        if not self.issues:
            return "the log is not valid"
        if self.n_issues == 1:
            return str(self.issues[0])
        lines = [f"{self.n_issues} problems in the log:"]
        lines += [f"  {issue}" for issue in self.issues[:SHOWN_ISSUES]]
        if self.n_issues > SHOWN_ISSUES:
            lines.append(f"  ... and {self.n_issues - SHOWN_ISSUES} more")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self._format()

    def __reduce__(self):  # keep the issues when pickled (multiprocessing, Ray)
        return (type(self), (self.issues, self.n_issues))


class TrendImportError(LogValidationError):
    """A BMS trend export or its point map cannot be imported (:mod:`bsel.logs.importer`); each issue names the
    file, line and field (the CSV column or point-map field)."""


class UnknownZoneError(InputError, KeyError):
    """A zone was asked for that the log table does not contain; the message lists those it contains."""

    def __init__(self, zone: str, known: Iterable[str]) -> None:
        self.zone = zone
        self.known: list[str] = sorted(known)
        super().__init__(zone)

    def __str__(self) -> str:
        known = ", ".join(f"'{z}'" for z in self.known) or "none"
        return f"zone '{self.zone}' is not in the logs; the logs contain the zones {known}"

    def __reduce__(self):
        return (type(self), (self.zone, self.known))
