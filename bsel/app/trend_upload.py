"""The app's import of a BMS trend export: uploaded export files and point map in, the session's logs out.

:func:`import_trend_upload` checks the uploads (type, size), runs :func:`bsel.logs.importer.import_trends` on
them and writes the imported logs into the session's folder; every problem comes back as a
:class:`~bsel.logs.LogIssue` naming file, line and field, never as an exception. :func:`point_map_template_csv`
makes the point-map template of the building, its rows filled with the guesses from the export's point names.
The Logs page (``pages/logs.py``) only shows these.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from bsel.app.uploads import LOG_TYPES, LogSource, UploadError, check_upload, file_digest, safe_name
from bsel.logs import LogIssue
from bsel.logs.errors import TrendImportError
from bsel.logs.import_report import ImportReport
from bsel.logs.importer import ImportConfig, import_trends
from bsel.logs.pointmap import write_point_map_template
from bsel.logs.trends import read_trends

__all__ = [
    "COMMON_TIMEZONES",
    "PROVENANCE_COLUMNS",
    "TrendImport",
    "import_trend_upload",
    "point_map_template_csv",
    "provenance_frame",
    "segments_frame",
]

#: Time zones offered first (IANA names); any other can be typed.
COMMON_TIMEZONES = (
    "America/New_York",
    "America/Chicago",
    "America/Denver",
    "America/Phoenix",
    "America/Los_Angeles",
    "America/Anchorage",
    "Pacific/Honolulu",
)
#: Columns of the provenance table shown to the user.
PROVENANCE_COLUMNS = ("column", "made from", "points", "filled steps", "spread steps")


@dataclass
class TrendImport:
    """Outcome of an uploaded trend import.

    Attributes
    ----------
    sources : the imported log files written (one per gap-free segment, in time order); empty on failure.
    used : index into ``sources`` of the log the session uses: the longest segment (the logs of a session must
        be gap-free).
    report : the provenance report (``None`` on failure).
    issues : every problem found, each naming file, line and field; empty on success.
    """

    sources: list[LogSource] = field(default_factory=list)
    used: int = 0
    report: ImportReport | None = None
    issues: list[LogIssue] = field(default_factory=list)


def _checked(files: Sequence[tuple[str, bytes]], max_bytes: int, issues: list[LogIssue]) -> list[tuple[str, bytes]]:
    out = []
    for name, data in files:
        try:
            out.append((check_upload(name, data, LOG_TYPES, max_bytes), data))
        except UploadError as err:
            issues.append(LogIssue(safe_name(name), None, None, str(err).split(": ", 1)[-1]))
    return out


def import_trend_upload(
    files: Sequence[tuple[str, bytes]],
    point_map: tuple[str, bytes] | None,
    model,
    folder: str | Path,
    *,
    timezone: str,
    max_fill_minutes: int = 30,
    absent_carriers: Sequence[str] = (),
    max_bytes: int,
) -> TrendImport:
    """Import uploaded trend export ``files`` (``(name, bytes)``) with the uploaded ``point_map`` for ``model``.

    On success the logs are written as ``<folder>/<digest>/imported.csv`` (``imported_1.csv``, ... for several
    segments) with the report beside them (``imported.import.json``); nothing is written on failure.
    """
    issues: list[LogIssue] = []
    checked = _checked(files, max_bytes, issues)
    if not files:
        issues.append(LogIssue("<upload>", None, None, "no trend export file uploaded"))
    pmap = _checked([point_map], max_bytes, issues) if point_map is not None else []
    if point_map is None:
        issues.append(LogIssue("<upload>", None, "point map", "no point map uploaded (download the template below)"))
    if issues:
        return TrendImport(issues=issues)
    config = ImportConfig(
        timezone.strip(), max_fill_minutes=int(max_fill_minutes), absent_carriers=tuple(absent_carriers)
    )
    try:
        result = import_trends(
            [d for _, d in checked], pmap[0][1], model, config, names=[n for n, _ in checked], map_name=pmap[0][0]
        )
    except TrendImportError as err:
        return TrendImport(issues=list(err.issues))
    h = hashlib.sha256(repr(config).encode())
    for name, data in [*checked, *pmap]:
        h.update(name.encode() + b"\0" + file_digest(data).encode())
    out = Path(folder) / h.hexdigest()[:16] / "imported.csv"
    paths = [p for p in result.write(out) if p.suffix == ".csv"]
    stem = Path(checked[0][0]).stem + (f" +{len(checked) - 1}" if len(checked) > 1 else "")
    sources = [
        LogSource(
            f"{stem} (imported{f', log {k + 1} of {len(paths)}' if len(paths) > 1 else ''})",
            str(p),
            file_digest(p.read_bytes()),
        )
        for k, p in enumerate(paths)
    ]
    used = max(range(len(sources)), key=lambda k: result.report.segments[k][2])
    return TrendImport(sources, used, result.report)


def provenance_frame(report: ImportReport) -> pd.DataFrame:
    """Where every log column came from: one row per column written, then one per optional column not written."""
    rows = []
    for c in report.columns:
        points = [f"{target}: {', '.join(ps)}" for target, ps in c.points.items() if ps]
        shown = "; ".join(points[:3]) + (f"; ... ({len(points)} zones / loops)" if len(points) > 3 else "")
        rows.append((c.column, c.rule, shown, c.filled_steps, c.spread_steps))
    rows += [(col, f"not written: {why}", "", 0, 0) for col, why in report.absent.items()]
    return pd.DataFrame(rows, columns=list(PROVENANCE_COLUMNS))


def segments_frame(report: ImportReport) -> pd.DataFrame:
    """The imported logs, one row per gap-free segment."""
    return pd.DataFrame(
        [(k, a, b, n) for k, (a, b, n) in enumerate(report.segments, start=1)],
        columns=["log", "first step", "last step", "steps"],
    )


def point_map_template_csv(
    model, folder: str | Path, files: Sequence[tuple[str, bytes]] = (), timezone: str = "UTC"
) -> tuple[bytes, str | None]:
    """The point-map template of ``model`` as CSV bytes, its ``point`` and ``unit`` filled with the guesses from
    the point names of the uploaded export ``files`` (if any); and why no guesses were made (``None`` if they
    were, or no file was given)."""
    points: list[str] = []
    why = None
    if files:
        try:
            points = sorted(read_trends([d for _, d in files], timezone, names=[safe_name(n) for n, _ in files]))
        except TrendImportError as err:
            why = f"the export could not be read, so no point is suggested: {err.issues[0]}"
    path = write_point_map_template(model, Path(folder) / "point_map_template.csv", points)
    return path.read_bytes(), why
