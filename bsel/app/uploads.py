"""Safe handling of uploaded files: size and type checks, a per-session folder, and log validation.

Uploaded bytes are only ever written to disk under a sanitised name inside the session's own temporary folder
and read back as text (CSV, IDF, epJSON, EPW). Nothing uploaded is executed, imported or unpickled.
"""

from __future__ import annotations

import hashlib
import re
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from bsel.logs import LogIssue, LogTable, LogValidationError, load_logs

__all__ = [
    "ISSUE_COLUMNS",
    "LOG_TYPES",
    "MODEL_TYPES",
    "WEATHER_TYPES",
    "LogSource",
    "UploadError",
    "check_log_uploads",
    "check_upload",
    "file_digest",
    "issues_frame",
    "load_log_sources",
    "new_session_dir",
    "safe_name",
    "save_upload",
]

LOG_TYPES = ("csv",)
MODEL_TYPES = ("idf", "epjson", "json")
WEATHER_TYPES = ("epw",)
#: Columns of the table of log problems shown to the user.
ISSUE_COLUMNS = ("file", "row", "column", "message")
_SESSION_PREFIX = "bsel-app-"
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


class UploadError(ValueError):
    """An uploaded file is refused (empty, too large, wrong type); the message names the file."""


@dataclass(frozen=True)
class LogSource:
    """One log file the session uses: the name shown in messages, where it lies, and a digest of its bytes.

    The digest keys the caches, so the same bytes uploaded twice are parsed once.
    """

    name: str
    path: str
    digest: str


def file_digest(data: bytes) -> str:
    """SHA-256 of the bytes (hex, first 16 digits)."""
    return hashlib.sha256(data).hexdigest()[:16]


def safe_name(name: str, default: str = "upload") -> str:
    """A file name without any folder part and with only ``A-Za-z0-9._-`` (others become ``_``)."""
    base = Path(str(name).replace("\\", "/")).name
    base = _UNSAFE.sub("_", base).strip("._") or default
    return base[:120]


def new_session_dir(root: str | Path | None = None) -> Path:
    """A fresh private folder for one browser session's uploads (mode 0700)."""
    return Path(tempfile.mkdtemp(prefix=_SESSION_PREFIX, dir=None if root is None else str(root)))


def check_upload(name: str, data: bytes, allowed: Sequence[str], max_bytes: int) -> str:
    """The sanitised name of an upload that passes the type and size checks; else :class:`UploadError`."""
    shown = safe_name(name)
    suffix = Path(shown).suffix.lower().lstrip(".")
    if suffix not in allowed:
        raise UploadError(f"{shown}: expected a {' or '.join('.' + a for a in allowed)} file, got '.{suffix}'")
    if len(data) == 0:
        raise UploadError(f"{shown}: the file is empty")
    if len(data) > max_bytes:
        raise UploadError(
            f"{shown}: {len(data) / 2**20:.1f} MB is more than the {max_bytes / 2**20:.0f} MB accepted for "
            "this kind of file"
        )
    return shown


def save_upload(name: str, data: bytes, folder: str | Path, *, allowed: Sequence[str], max_bytes: int) -> Path:
    """Check an upload and write it into ``folder`` as ``<digest>_<safe name>``; returns the path.

    Raises
    ------
    UploadError
        If the extension is not in ``allowed``, the file is empty or larger than ``max_bytes``.
    """
    shown = check_upload(name, data, allowed, max_bytes)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{file_digest(data)}_{shown}"
    if not path.exists():
        tmp = path.with_name(path.name + ".part")
        tmp.write_bytes(data)
        tmp.replace(path)
    return path


def issues_frame(issues: Iterable[LogIssue]) -> pd.DataFrame:
    """The issues as a table ``file, row, column, message`` (``row`` is the 1-based CSV line, header = 1)."""
    from bsel.app.ui import page_help

    rows = [(i.file, i.row, i.column, page_help(i.message)) for i in issues]
    frame = pd.DataFrame(rows, columns=list(ISSUE_COLUMNS))
    frame["row"] = frame["row"].astype("Int64")
    return frame


def check_log_uploads(
    files: Sequence[tuple[str, bytes]], folder: str | Path, *, max_bytes: int, zones: Iterable[str] | None = None
) -> tuple[list[LogSource], list[LogIssue]]:
    """Validate uploaded log CSVs and keep the valid ones in ``folder``.

    Every file is checked (size, type, then the full log format against the building's ``zones``) and, if
    more than one is valid, so is their union (no duplicated steps, no gaps). Nothing is kept unless all
    files are valid.

    Returns
    -------
    (sources, issues)
        ``sources``: one :class:`LogSource` per file, in the order given, when there are no issues (else
        empty). ``issues``: every problem found, each naming its file, CSV line and column where that applies.
    """
    zones = None if zones is None else list(zones)
    issues: list[LogIssue] = []
    tables: list[LogTable] = []
    checked: list[tuple[str, bytes]] = []
    for name, data in files:
        try:
            shown = check_upload(name, data, LOG_TYPES, max_bytes)
        except UploadError as err:
            issues.append(LogIssue(safe_name(name), None, None, str(err).split(": ", 1)[-1]))
            continue
        try:
            tables.append(load_logs(data, zones=zones, name=shown))
            checked.append((shown, data))
        except LogValidationError as err:
            issues.extend(err.issues)
    if not issues and len(tables) > 1:
        try:
            LogTable.concat(tables)
        except LogValidationError as err:
            issues.extend(err.issues)
    if issues:
        return [], issues
    sources = []
    for shown, data in checked:
        path = save_upload(shown, data, folder, allowed=LOG_TYPES, max_bytes=max_bytes)
        sources.append(LogSource(shown, str(path), file_digest(data)))
    return sources, []


def load_log_sources(sources: Sequence[LogSource], zones: Iterable[str] | None = None) -> LogTable:
    """Read and join the log files of a session (already validated once, so normally no error)."""
    zones = None if zones is None else list(zones)
    tables = [load_logs(Path(s.path).read_bytes(), zones=zones, name=s.name) for s in sources]
    return LogTable.concat(tables)
