"""Load and validate BMS logs in the bsel log format (:mod:`bsel.logs.schema`, ``docs/LOG_FORMAT.md``).

:func:`load_logs` reads one CSV file (a path, bytes or a file-like object such as a Streamlit upload),
checks it against the schema and returns a typed :class:`LogTable`; every problem found is reported at once
in a :class:`~bsel.logs.errors.LogValidationError` naming file, line and column. :func:`to_arrays` turns the
rows of one zone into the arrays the OPE estimators consume.

All checks are vectorised; only the (capped) issue messages are formatted row by row, so a two-week log of
22 zones (about 32,000 rows) loads in a fraction of a second. Files are never unpickled or otherwise
interpreted beyond CSV: binary content is refused before parsing.
"""

from __future__ import annotations

import csv
import difflib
import io
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
import pandas as pd

from bsel.comfort import zone_discomfort
from bsel.logs.errors import MAX_ISSUES_PER_CHECK, LogIssue, LogValidationError, UnknownZoneError
from bsel.logs.schema import (
    ALL_COLUMNS,
    COLUMN_BY_NAME,
    COLUMNS,
    OPTIONAL_COLUMNS,
    REQUIRED_COLUMNS,
    STEP_MINUTES,
    Column,
)
from bsel.spaces import STATE_NAMES

#: The timestamp format of the logs (``YYYY-MM-DD HH:MM``); ``YYYY-MM-DD HH:MM:SS`` is accepted too.
TIMESTAMP_FORMAT = "%Y-%m-%d %H:%M"
#: Columns whose name starts with this prefix are user extensions: kept (as text) but ignored by bsel.
EXTENSION_PREFIX = "x_"
#: Cell values (compared lower-case) that mark missing data; they are reported like blank cells.
MISSING_MARKERS: frozenset[str] = frozenset({"nan", "-nan", "na", "n/a", "#n/a", "null", "none"})

PathOrBuffer = str | os.PathLike[str] | bytes | bytearray | memoryview | IO[bytes] | IO[str]

__all__ = [
    "EXTENSION_PREFIX",
    "LogTable",
    "MISSING_MARKERS",
    "PathOrBuffer",
    "TIMESTAMP_FORMAT",
    "ZoneArrays",
    "check_logs",
    "format_table_markdown",
    "load_logs",
    "to_arrays",
]

_STEP = pd.Timedelta(minutes=STEP_MINUTES)
_DAY = pd.Timedelta(days=1)
_TEXT = Column("", "", "text", None, None, False, "")  # how columns that are not in the schema are read
# Leading bytes of binary formats a log might be confused with (checked before any decoding or parsing).
_MAGIC: tuple[tuple[bytes, str], ...] = (
    (b"PK\x03\x04", "a ZIP archive (an .xlsx workbook is one: export the sheet as CSV UTF-8)"),
    (b"PK\x05\x06", "an empty ZIP archive"),
    (b"\x1f\x8b", "a gzip-compressed file (decompress it first)"),
    (b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1", "an old Excel .xls workbook (export the sheet as CSV UTF-8)"),
    (b"PAR1", "a Parquet file"),
    (b"\x93NUMPY", "a NumPy .npy array"),
    (b"SQLite format 3\x00", "an SQLite database"),
    (b"%PDF", "a PDF document"),
)


# ------------------------------------------------------------------------------------------------------------
# Records
# ------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ZoneArrays:
    """The logged steps of one zone as arrays, in time order; what the OPE estimators consume.

    Attributes
    ----------
    states : float64 array, shape ``(N, 6)``, the state at the start of each step, columns in
        :data:`bsel.spaces.STATE_NAMES` order (degC, W/m2, h, %, degC, 0/1).
    actions : float64 array, shape ``(N,)``, the logged minimum air-flow fraction in effect during each step.
    reheat_kwh : float64 array, shape ``(N,)``, zone reheat coil energy per step (kWh).
    cooling_kwh : float64 array, shape ``(N,)``, air-loop cooling coil energy per step (kWh).
    hvac_on : bool array, shape ``(N,)``, whether the zone's air loop ran during the step.
    timestamps : datetime64[ns] array, shape ``(N,)``, start of each step. When HVAC-off steps are excluded
        the steps are no longer contiguous: consecutive entries may be more than 15 minutes apart.
    zone : the zone the rows belong to.
    n_excluded : how many of the zone's logged steps were left out because the air loop was off.
    columns : further per-step arrays ``(N,)`` an objective may need: the zone's share of the building's HVAC
        energy per carrier group (``zone_<group>_kwh``, when the logs have them) and ``discomfort_kh`` (when the
        logs have setpoints). A column the logs lack is absent, never zero.
    """

    states: np.ndarray
    actions: np.ndarray
    reheat_kwh: np.ndarray
    cooling_kwh: np.ndarray
    hvac_on: np.ndarray
    timestamps: np.ndarray
    zone: str = ""
    n_excluded: int = 0
    columns: dict[str, np.ndarray] = field(default_factory=dict)

    def reward_columns(self) -> dict[str, np.ndarray]:
        """Every per-step array an objective can use, by log column name."""
        return {"reheat_kwh": self.reheat_kwh, "cooling_kwh": self.cooling_kwh, **self.columns}

    def __len__(self) -> int:
        return int(self.actions.shape[0])


@dataclass(eq=False, repr=False)
class LogTable:
    """A validated log: one row per (timestamp, zone), typed and sorted.

    Build it with :func:`load_logs`, :meth:`from_frame` or :meth:`concat`, which validate; the constructor
    itself does not check anything.

    Attributes
    ----------
    frame : the rows, sorted by zone then timestamp, index ``0..n-1``. ``timestamp`` is datetime64[ns],
        ``zone`` str, ``hour`` and the 0/1 flags int64, the other schema columns float64. Required columns
        come first in schema order, then the optional columns present, then user extension columns
        (``x_...``, as text).
    source : where the rows came from (a file name, or several joined by ``", "``).
    origins : for each row of ``frame``, the ``file`` and CSV ``line`` it was read from (used in messages);
        ``None`` for a table built in code, whose rows are then located as in the CSV :meth:`to_csv` writes.
    """

    frame: pd.DataFrame
    source: str = "<logs>"
    origins: pd.DataFrame | None = None

    # -- constructors ----------------------------------------------------------------------------------------

    @classmethod
    def from_frame(
        cls, frame: pd.DataFrame, *, source: str = "<frame>", zones: Iterable[str] | None = None
    ) -> LogTable:
        """Validate a DataFrame in the log format (e.g. logs built in code) as if it were a CSV file.

        Row ``i`` of ``frame`` is reported as line ``i + 2``. Timestamps may be datetimes or text.
        """
        text = frame.to_csv(index=False, date_format=TIMESTAMP_FORMAT, lineterminator="\n")
        return load_logs(text.encode("utf-8"), zones=zones, name=source)

    @classmethod
    def concat(cls, tables: Iterable[LogTable]) -> LogTable:
        """Join several tables (e.g. uploaded CSVs of different zones or consecutive periods) into one.

        Only the optional and extension columns present in every table are kept. The union is checked again
        for duplicated (timestamp, zone) pairs and, per zone, for gaps between the periods.

        Raises
        ------
        LogValidationError
            If a (timestamp, zone) pair occurs in more than one table, or a zone's steps are not regular
            across the tables; messages name the file and line of each row concerned.
        ValueError
            If ``tables`` is empty.
        """
        tables = list(tables)
        if not tables:
            raise ValueError("LogTable.concat needs at least one table")
        if len(tables) == 1:
            return tables[0]
        extra = [c for c in tables[0].frame.columns if c not in REQUIRED_COLUMNS]
        extra = [c for c in extra if all(c in t.frame.columns for t in tables[1:])]
        columns = list(REQUIRED_COLUMNS) + extra
        frame = pd.concat([t.frame[columns] for t in tables], ignore_index=True)
        origins = pd.concat([t._origins() for t in tables], ignore_index=True)
        files = origins["file"].to_numpy(dtype=object)
        lines = origins["line"].to_numpy(dtype=np.int64)
        issues = _Issues(files, lines)
        _check_sequence(issues, frame["timestamp"], frame["zone"])
        issues.raise_if_any()
        order = _sort_order(frame)
        sources = ", ".join(dict.fromkeys(t.source for t in tables))
        return cls(frame.iloc[order].reset_index(drop=True), sources, origins.iloc[order].reset_index(drop=True))

    # -- figures ---------------------------------------------------------------------------------------------

    @property
    def zones(self) -> list[str]:
        """The zones in the logs, sorted."""
        return sorted(self.frame["zone"].unique().tolist())

    @property
    def start(self) -> pd.Timestamp:
        """Start of the first logged step."""
        return pd.Timestamp(self.frame["timestamp"].min())

    @property
    def end(self) -> pd.Timestamp:
        """Start of the last logged step (the period ends 15 minutes later)."""
        return pd.Timestamp(self.frame["timestamp"].max())

    @property
    def n_rows(self) -> int:
        """Number of rows (steps of all zones)."""
        return len(self.frame)

    @property
    def n_steps(self) -> dict[str, int]:
        """Number of logged steps of each zone, by zone name (zones may cover different periods)."""
        counts = self.frame.groupby("zone", sort=True).size()
        return {str(z): int(n) for z, n in counts.items()}

    @property
    def days(self) -> float:
        """Length of the logged period in days, from the start of the first step to the end of the last."""
        if self.frame.empty:
            return 0.0
        return float((self.end - self.start + _STEP) / _DAY)

    @property
    def hvac_on_share(self) -> float:
        """Share of rows in which the air loop ran (0-1); HVAC-off rows are excluded from OPE by default."""
        return float(self.frame["hvac_on"].mean()) if len(self.frame) else 0.0

    @property
    def optional_columns(self) -> list[str]:
        """The optional schema columns present, in schema order."""
        return [c for c in OPTIONAL_COLUMNS if c in self.frame.columns]

    @property
    def extension_columns(self) -> list[str]:
        """The user extension columns (``x_...``) present; kept but ignored by bsel."""
        return [c for c in self.frame.columns if c not in COLUMN_BY_NAME]

    def zone_frame(self, zone: str) -> pd.DataFrame:
        """The rows of one zone in time order, index ``0..n-1``.

        Raises
        ------
        UnknownZoneError
            (a ``KeyError``) if the logs have no rows of ``zone``; the message lists the zones they have.
        """
        mask = self.frame["zone"] == zone
        if not mask.any():
            raise UnknownZoneError(zone, self.zones)
        return self.frame.loc[mask].reset_index(drop=True)

    def summary(self) -> dict[str, Any]:
        """Key figures of the logs, JSON-serialisable (timestamps as ``YYYY-MM-DD HH:MM`` text).

        Keys: ``source``, ``zones`` (sorted list), ``n_zones``, ``start`` and ``end`` (first and last step
        start), ``days``, ``rows``, ``steps_per_zone`` (dict), ``hvac_on_rows``, ``hvac_on_rows_per_zone``
        (dict), ``hvac_on_share``, ``optional_columns``, ``extension_columns``.
        """
        on = self.frame.groupby("zone", sort=True)["hvac_on"].sum()
        empty = self.frame.empty
        return {
            "source": self.source,
            "zones": self.zones,
            "n_zones": len(self.zones),
            "start": None if empty else self.start.strftime(TIMESTAMP_FORMAT),
            "end": None if empty else self.end.strftime(TIMESTAMP_FORMAT),
            "days": self.days,
            "rows": self.n_rows,
            "steps_per_zone": self.n_steps,
            "hvac_on_rows": int(self.frame["hvac_on"].sum()),
            "hvac_on_rows_per_zone": {str(z): int(n) for z, n in on.items()},
            "hvac_on_share": self.hvac_on_share,
            "optional_columns": self.optional_columns,
            "extension_columns": self.extension_columns,
        }

    def to_csv(self, path: str | os.PathLike[str] | None = None) -> str | None:
        """Write the table in the log format (UTF-8, comma-separated); return the text if ``path`` is None."""
        text = self.frame.to_csv(index=False, date_format=TIMESTAMP_FORMAT, lineterminator="\n")
        if path is None:
            return text
        Path(path).write_text(text, encoding="utf-8")
        return None

    def __repr__(self) -> str:
        if self.frame.empty:
            return f"LogTable(source={self.source!r}, rows=0)"
        return (
            f"LogTable(source={self.source!r}, zones={len(self.zones)}, rows={self.n_rows}, "
            f"{self.start:%Y-%m-%d %H:%M} to {self.end:%Y-%m-%d %H:%M})"
        )

    def _origins(self) -> pd.DataFrame:
        if self.origins is not None:
            return self.origins
        n = len(self.frame)
        return pd.DataFrame({"file": [self.source] * n, "line": np.arange(2, n + 2, dtype=np.int64)})


# ------------------------------------------------------------------------------------------------------------
# Public functions
# ------------------------------------------------------------------------------------------------------------


def load_logs(path_or_buffer: PathOrBuffer, *, zones: Iterable[str] | None = None, name: str | None = None) -> LogTable:
    """Read and validate one log file in the bsel log format.

    Parameters
    ----------
    path_or_buffer : a path (str or path-like), the file's bytes, or a binary or text file-like object (e.g. a
        Streamlit ``UploadedFile``). Text must be UTF-8 (a UTF-8 byte-order mark is accepted).
    zones : the zone names of the building the logs belong to; every logged zone must be one of them. Names
        are matched case-insensitively, as EnergyPlus does, and rewritten to the building's spelling.
        ``None``: any zone names are accepted.
    name : the file name to use in messages and as :attr:`LogTable.source` (default: the path as given, or the
        buffer's ``name`` attribute, or ``"<upload>"``).

    Returns
    -------
    LogTable
        The rows, typed and sorted by zone then timestamp.

    Raises
    ------
    LogValidationError
        Listing every problem found (see ``docs/LOG_FORMAT.md`` for the checks).
    OSError
        If a path cannot be read.
    """
    data, file = _read_source(path_or_buffer, name)
    text = _decode(data, file)
    frame, lines = _parse(text, file, zones)
    origins = pd.DataFrame({"file": [file] * len(frame), "line": lines})
    order = _sort_order(frame)
    return LogTable(frame.iloc[order].reset_index(drop=True), file, origins.iloc[order].reset_index(drop=True))


def check_logs(
    path: PathOrBuffer, zones: Iterable[str] | None = None, *, name: str | None = None
) -> tuple[LogTable | None, list[LogIssue]]:
    """Validate a log file without raising, for the CLI: ``(table, [])`` if valid, else ``(None, issues)``.

    An unreadable path is reported as one issue too. At most :data:`~bsel.logs.errors.MAX_ISSUES` issues are
    returned.
    """
    try:
        return load_logs(path, zones=zones, name=name), []
    except LogValidationError as err:
        return None, list(err.issues)
    except OSError as err:
        file = name or (str(path) if isinstance(path, str | os.PathLike) else "<upload>")
        return None, [LogIssue(file, None, None, f"cannot read the file: {err.strerror or err}")]


def to_arrays(table: LogTable, zone: str, *, include_hvac_off: bool = False) -> ZoneArrays:
    """The steps of one zone as arrays for the OPE estimators.

    Parameters
    ----------
    table : validated logs.
    zone : the zone whose rows are taken (only its rows: each zone gets its own arrays).
    include_hvac_off : keep the steps in which the air loop was off. They carry no information about the
        action (fraction 0, no reheat), so by default they are left out; :attr:`ZoneArrays.n_excluded` says
        how many.

    Raises
    ------
    UnknownZoneError
        (a ``KeyError``) if ``zone`` has no rows in ``table``.
    """
    zf = table.zone_frame(zone)
    on = zf["hvac_on"].to_numpy(dtype=np.int64) == 1
    keep = np.ones(len(zf), dtype=bool) if include_hvac_off else on
    zf = zf.loc[keep]
    columns = {c: zf[c].to_numpy(dtype=np.float64) for c in zf.columns if c.startswith("zone_") and c.endswith("_kwh")}
    if {"heating_setpoint_c", "cooling_setpoint_c"} <= set(zf.columns):
        columns["discomfort_kh"] = zone_discomfort(zf, STEP_MINUTES / 60).to_numpy(dtype=np.float64)
    return ZoneArrays(
        states=zf[list(STATE_NAMES)].to_numpy(dtype=np.float64),
        actions=zf["action"].to_numpy(dtype=np.float64),
        reheat_kwh=zf["reheat_kwh"].to_numpy(dtype=np.float64),
        cooling_kwh=zf["cooling_kwh"].to_numpy(dtype=np.float64),
        hvac_on=on[keep],
        timestamps=zf["timestamp"].to_numpy(dtype="datetime64[ns]"),
        zone=zone,
        n_excluded=int((~keep).sum()),
        columns=columns,
    )


def format_table_markdown(columns: Sequence[Column] = COLUMNS) -> str:
    """The column table of the log format as Markdown (the table in ``docs/LOG_FORMAT.md`` is this output)."""
    kinds = {"timestamp": "timestamp", "text": "text", "float": "number", "int": "integer", "flag": "flag"}
    rows = [
        "| column | unit | type | range | required | description |",
        "|---|---|---|---|---|---|",
    ]
    for c in columns:
        rows.append(
            f"| `{c.name}` | {c.unit} | {kinds.get(c.kind, c.kind)} | {_range_text(c)} | "
            f"{'yes' if c.required else 'no'} | {c.description} |"
        )
    return "\n".join(rows) + "\n"


# ------------------------------------------------------------------------------------------------------------
# Reading and decoding
# ------------------------------------------------------------------------------------------------------------


def _read_source(source: PathOrBuffer, name: str | None) -> tuple[bytes | str, str]:
    if isinstance(source, str | os.PathLike):
        return Path(source).read_bytes(), name or str(source)
    if isinstance(source, bytes | bytearray | memoryview):
        return bytes(source), name or "<upload>"
    if hasattr(source, "getvalue"):  # BytesIO, StringIO, Streamlit UploadedFile: the whole content
        data = source.getvalue()
    elif hasattr(source, "read"):
        data = source.read()
    else:
        raise TypeError(f"load_logs expects a path, bytes or a file-like object, not {type(source).__name__}")
    file = name or str(getattr(source, "name", "") or "<upload>")
    if isinstance(data, bytes | bytearray | memoryview):
        return bytes(data), file
    return str(data), file


def _decode(data: bytes | str, file: str) -> str:
    if isinstance(data, str):
        if "\x00" in data:
            raise LogValidationError([LogIssue(file, None, None, _binary_message(None))])
        return data.removeprefix("\ufeff")
    head = data[:16]
    for magic, what in _MAGIC:
        if head.startswith(magic):
            raise LogValidationError([LogIssue(file, None, None, _binary_message(what))])
    if len(head) > 1 and head[0] == 0x80 and 2 <= head[1] <= 5:
        what = "a Python pickle (bsel never unpickles files)"
        raise LogValidationError([LogIssue(file, None, None, _binary_message(what))])
    if head.startswith((b"\xff\xfe", b"\xfe\xff")) or _looks_utf16(data):
        msg = "the file is UTF-16 encoded; it must be UTF-8 (re-save or export it as 'CSV UTF-8')"
        raise LogValidationError([LogIssue(file, None, None, msg)])
    if b"\x00" in data:
        raise LogValidationError([LogIssue(file, None, None, _binary_message(None))])
    data = data.removeprefix(b"\xef\xbb\xbf")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise LogValidationError([_encoding_issue(data, err, file)]) from None


def _looks_utf16(data: bytes) -> bool:
    sample = data[:4096]
    if len(sample) < 8:
        return False
    half = len(sample) // 2
    even, odd = sample[0::2].count(0), sample[1::2].count(0)  # ASCII text in UTF-16: every other byte is NUL
    return max(even, odd) > 0.4 * half and min(even, odd) < 0.05 * half


def _binary_message(what: str | None) -> str:
    kind = f"it looks like {what}" if what else "it contains NUL bytes"
    return f"the file is binary, not a CSV text file: {kind}; it was not read"


def _encoding_issue(data: bytes, err: UnicodeDecodeError, file: str) -> LogIssue:
    line_start = data.rfind(b"\n", 0, err.start) + 1
    row = data.count(b"\n", 0, err.start) + 1
    header = data.split(b"\n", 1)[0].decode("utf-8", errors="replace").strip().split(",")
    field_no = data.count(b",", line_start, err.start)
    column = header[field_no].strip() if row > 1 and field_no < len(header) else None
    byte = data[err.start]
    try:
        shown = f" ('{bytes([byte]).decode('cp1252')}' in Windows-1252)"
    except UnicodeDecodeError:
        shown = ""
    n_bad = 0  # lines with bytes that are not UTF-8, counted cheaply per line only on this error path
    for raw in data.split(b"\n"):
        try:
            raw.decode("utf-8")
        except UnicodeDecodeError:
            n_bad += 1
    more = f" ({n_bad} lines have such bytes)" if n_bad > 1 else ""
    msg = (
        f"byte 0x{byte:02X}{shown} is not valid UTF-8{more}: the file must be UTF-8 encoded "
        "(it may be Latin-1 / Windows-1252; re-save or export it as 'CSV UTF-8')"
    )
    return LogIssue(file, row, column, msg)


# ------------------------------------------------------------------------------------------------------------
# Parsing and checks
# ------------------------------------------------------------------------------------------------------------


class _Issues:
    """Collects issues: counts all of them, records at most MAX_ISSUES_PER_CHECK per check."""

    def __init__(self, files: str | np.ndarray, lines: np.ndarray | None = None) -> None:
        self.files = files
        self.lines = lines
        self.issues: list[LogIssue] = []
        self.n = 0

    def file_of(self, i: int) -> str:
        return self.files if isinstance(self.files, str) else str(self.files[i])

    def where(self, i: int, other: int) -> str:
        """Location of row ``i`` as seen from an issue about row ``other``: 'line 5' or 'a.csv, line 5'."""
        assert self.lines is not None
        same = self.file_of(i) == self.file_of(other)
        return f"line {self.lines[i]}" if same else f"{self.file_of(i)}, line {self.lines[i]}"

    def add(self, message: str, row: int | None = None, column: str | None = None) -> None:
        file = self.files if isinstance(self.files, str) else str(self.files[0])
        self.issues.append(LogIssue(file, row, column, message))
        self.n += 1

    def add_rows(self, mask: Any, column: str | None, message: Callable[[int], str]) -> None:
        assert self.lines is not None
        idx = np.flatnonzero(np.asarray(mask, dtype=bool))
        self.n += len(idx)
        for i in idx[:MAX_ISSUES_PER_CHECK]:
            self.issues.append(LogIssue(self.file_of(int(i)), int(self.lines[i]), column, message(int(i))))

    def raise_if_any(self) -> None:
        if not self.n:
            return
        order = {f: k for k, f in enumerate(dict.fromkeys(i.file for i in self.issues))}
        issues = sorted(self.issues, key=lambda i: (order[i.file], i.row or 0))
        raise LogValidationError(issues, self.n)


def _parse(text: str, file: str, zones: Iterable[str] | None) -> tuple[pd.DataFrame, np.ndarray]:
    """Check the text of one file; return the typed (unsorted) frame and the CSV line of each row."""
    issues = _Issues(file)
    text = text.replace("\r\n", "\n").replace("\r", "\n").rstrip()
    if not text.strip():
        issues.add(f"the file is empty; a log starts with the header line {','.join(REQUIRED_COLUMNS)}")
        issues.raise_if_any()

    header_line, _, body = text.partition("\n")
    header = [h.strip() for h in next(csv.reader([header_line]))]
    if len(header) == 1:
        for delim, label in ((";", "';'"), ("\t", "a tab"), ("|", "'|'")):
            if delim in header[0]:
                issues.add(
                    f"the header is one field containing {label}: the file seems to be separated by {label}; "
                    "bsel logs must be comma-separated (',') with '.' as the decimal point",
                    row=1,
                )
                issues.raise_if_any()
    structural = _check_header(issues, header)
    if not body.strip():
        issues.add("the file has a header but no data rows")
        structural = True
    if structural:
        issues.raise_if_any()

    n_before = issues.n
    lines = _check_fields(issues, text, len(header))
    if issues.n > n_before:  # rows with the wrong number of fields would shift every column: stop here
        issues.raise_if_any()
    # Numeric columns are parsed by the C parser directly (fast); a column it cannot read as numbers, and any
    # column whose text a message needs, is read again as text (only on the error path).
    text_cols = {h: str for h in header if COLUMN_BY_NAME.get(h, _TEXT).kind in ("timestamp", "text")}
    raw = pd.read_csv(
        io.StringIO(text),
        header=None,
        skiprows=1,
        names=header,
        dtype=text_cols,
        keep_default_na=False,
        na_filter=False,
        skip_blank_lines=False,
    )
    if len(raw) != len(lines):  # defensive: should pandas and the line count ever disagree on quoted fields
        lines = np.arange(2, len(raw) + 2, dtype=np.int64)
    issues.lines = lines
    cells = _Cells(text, header, raw)

    out: dict[str, pd.Series] = {}
    for col in ALL_COLUMNS:
        if col not in raw.columns:
            continue
        spec = COLUMN_BY_NAME[col]
        if spec.kind == "timestamp":
            out[col] = _check_timestamps(issues, cells.text(col))
        elif spec.kind == "text":
            out[col] = _check_zones(issues, cells.text(col), zones)
        else:
            out[col] = _check_numbers(issues, cells, spec)
    if "hour" in out and "timestamp" in out:
        ts, hour = out["timestamp"], out["hour"]
        bad = ts.notna() & hour.notna() & (hour != ts.dt.hour)
        issues.add_rows(
            bad,
            "hour",
            lambda i: (
                f"hour {cells.text('hour')[i]} does not match the timestamp "
                f"{cells.text('timestamp')[i]} (hour {ts[i].hour})"
            ),
        )
    if "timestamp" in out and "zone" in out:
        _check_sequence(issues, out["timestamp"], out["zone"])
    issues.raise_if_any()

    frame = pd.DataFrame(index=raw.index)
    for col in ALL_COLUMNS:
        if col in out:
            kind = COLUMN_BY_NAME[col].kind
            s = out[col]
            if kind == "timestamp":
                s = s.astype("datetime64[ns]")
            elif kind == "text":
                s = s.astype(str)
            elif kind in ("int", "flag"):
                s = s.astype(np.int64)
            else:
                s = s.astype(np.float64)
            frame[col] = s
    for col in raw.columns:
        if col.startswith(EXTENSION_PREFIX):
            frame[col] = cells.text(col)
    return frame, lines


class _Cells:
    """The cells of one file: numbers as parsed by pandas, each column's stripped text read when needed."""

    def __init__(self, text: str, header: list[str], raw: pd.DataFrame) -> None:
        self._source = text
        self._header = header
        self.raw = raw
        self._text: dict[str, pd.Series] = {}

    def numbers(self, col: str) -> pd.Series | None:
        """The column as float64 if the parser read all of it as finite-or-infinite numbers, else ``None``."""
        s = self.raw[col]
        if pd.api.types.is_numeric_dtype(s) and not pd.api.types.is_bool_dtype(s):
            v = s.astype(np.float64)
            return None if v.isna().any() else v
        return None

    def text(self, col: str) -> pd.Series:
        """The column's cells as stripped text."""
        if col not in self._text:
            s = self.raw[col]
            if not pd.api.types.is_string_dtype(s):
                s = pd.read_csv(
                    io.StringIO(self._source),
                    header=None,
                    skiprows=1,
                    usecols=[self._header.index(col)],
                    dtype=str,
                    keep_default_na=False,
                    na_filter=False,
                    skip_blank_lines=False,
                ).iloc[:, 0]
                s.index = self.raw.index
            self._text[col] = s.str.strip()
        return self._text[col]


def _check_header(issues: _Issues, header: list[str]) -> bool:
    """Report header problems; return True if they make reading the rows pointless (empty/repeated names)."""
    structural = False
    seen: dict[str, int] = {}
    for k, h in enumerate(header, start=1):
        if not h:
            issues.add(f"column {k} of the header has no name", row=1)
            structural = True
        elif h in seen:
            issues.add(f"column '{h}' appears more than once (columns {seen[h]} and {k})", row=1)
            structural = True
        else:
            seen[h] = k
    missing = [c for c in REQUIRED_COLUMNS if c not in seen]
    absent = missing + [c for c in OPTIONAL_COLUMNS if c not in seen]
    suggested: set[str] = set()
    for h in seen:
        if h in COLUMN_BY_NAME or h.startswith(EXTENSION_PREFIX):
            continue
        guess = difflib.get_close_matches(h.lower(), absent, n=1, cutoff=0.6) or difflib.get_close_matches(
            h.lower(), ALL_COLUMNS, n=1, cutoff=0.6
        )
        suggested.update(guess)
        if guess and h.lower() == guess[0]:
            hint = f"did you mean '{guess[0]}'? (column names are lower-case)"
        elif guess:
            hint = f"did you mean '{guess[0]}'? (columns of your own must start with '{EXTENSION_PREFIX}')"
        else:
            hint = (
                f"see docs/LOG_FORMAT.md for the expected columns; names of your own columns must start with "
                f"'{EXTENSION_PREFIX}'"
            )
        issues.add(f"column '{h}' is not expected; {hint}", row=1)
    missing = [c for c in missing if c not in suggested]  # a misspelled name is reported once, with its fix
    if missing:
        names = ", ".join(f"'{c}'" for c in missing)
        plural = "s" if len(missing) > 1 else ""
        issues.add(f"missing required column{plural} {names}", row=1)
    return structural


def _check_fields(issues: _Issues, text: str, n_columns: int) -> np.ndarray:
    """Check every data line has as many fields as the header; return the CSV line of each data row."""
    if '"' in text:  # quoted fields may hold commas or line breaks: let the csv module count
        reader = csv.reader(io.StringIO(text))
        starts, counts, prev = [], [], 0
        for record in reader:
            starts.append(prev + 1)
            counts.append(len(record))
            prev = reader.line_num
        line_no = np.asarray(starts[1:], dtype=np.int64)
        n_fields = np.asarray(counts[1:], dtype=np.int64)
        blank = n_fields == 0
    else:  # count commas and visible characters per line on the bytes (vectorised)
        b = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
        line_of = np.cumsum(b == ord("\n"))  # 0-based line of each byte (a newline counts to the next line)
        n_lines = int(line_of[-1]) + 1

        def per_line(mask: np.ndarray) -> np.ndarray:
            return np.bincount(line_of[mask], minlength=n_lines)[1:]

        n_fields = per_line(b == ord(",")) + 1
        blank = per_line((b != ord(" ")) & (b != ord("\t")) & (b != ord("\n"))) == 0
        line_no = np.arange(2, n_lines + 1, dtype=np.int64)
    sub = _Issues(issues.files, line_no)
    sub.add_rows(blank, None, lambda i: "the line is empty; remove blank lines")
    sub.add_rows(
        (n_fields != n_columns) & ~blank,
        None,
        lambda i: f"the line has {n_fields[i]} fields but the header has {n_columns} columns",
    )
    issues.issues += sub.issues
    issues.n += sub.n
    return line_no


def _missing_issues(issues: _Issues, s: pd.Series, candidates: pd.Series, column: str) -> pd.Series:
    """Report blank cells and missing-data markers among ``candidates``; return the mask of those cells."""
    blank = candidates & (s == "")
    marker = candidates & ~blank & s.str.lower().isin(MISSING_MARKERS)
    issues.add_rows(blank, column, lambda i: "blank cell: every row needs a value")
    issues.add_rows(marker, column, lambda i: f"'{s[i]}' marks missing data: every row needs a value")
    return blank | marker


def _check_timestamps(issues: _Issues, s: pd.Series) -> pd.Series:
    """Parse and check the timestamps; return them with NaT where invalid."""
    ts = pd.to_datetime(s, format=TIMESTAMP_FORMAT, errors="coerce")
    retry = ts.isna() & (s != "")
    if retry.any():  # pandas writes seconds: accept 'YYYY-MM-DD HH:MM:SS' too
        ts[retry] = pd.to_datetime(s[retry], format=TIMESTAMP_FORMAT + ":%S", errors="coerce")
    bad = ts.isna()
    missing = _missing_issues(issues, s, bad, "timestamp")
    issues.add_rows(
        bad & ~missing,
        "timestamp",
        lambda i: f"'{s[i]}' is not a timestamp in the expected format YYYY-MM-DD HH:MM (e.g. 2017-01-01 00:15)",
    )
    return ts


def _check_zones(issues: _Issues, s: pd.Series, zones: Iterable[str] | None) -> pd.Series:
    """Check the zone names (against the building's if given); return them with NaN where invalid."""
    missing = _missing_issues(issues, s, pd.Series(True, index=s.index), "zone")
    ok = ~missing
    if zones is None:
        return s.where(ok)
    known = [zones] if isinstance(zones, str) else [str(z) for z in zones]
    by_lower = {z.lower(): z for z in known}
    # EnergyPlus names are case-insensitive: match so, and use the building's spelling
    canonical = s.str.lower().map(by_lower)
    unknown = ok & canonical.isna()
    if unknown.any():
        listed = ", ".join(f"'{z}'" for z in sorted(known)) or "(none)"
        firsts = pd.Series(np.flatnonzero(unknown.to_numpy()), index=s[unknown].to_numpy())
        counts = firsts.groupby(level=0, sort=False).size()
        first = firsts.groupby(level=0, sort=False).min()
        mask = np.zeros(len(s), dtype=bool)
        mask[first.to_numpy()] = True
        names = {int(i): str(z) for z, i in first.items()}

        def message(i: int) -> str:
            z = names[i]
            guess = difflib.get_close_matches(z, known, n=1, cutoff=0.6)
            hint = f"did you mean '{guess[0]}'? " if guess else ""
            n = int(counts[z])
            rows = f"{n} row{'s' if n > 1 else ''}, the first on this line"
            return f"zone '{z}' is not a zone of the building ({rows}); {hint}the building's zones are " + listed

        issues.add_rows(mask, "zone", message)  # one issue per unknown zone, not per row
    # unknown zones keep their own name, so that their steps are checked as a zone of their own
    return canonical.where(~unknown, s).where(ok)


def _check_numbers(issues: _Issues, cells: _Cells, spec: Column) -> pd.Series:
    """Parse and check a numeric column against its kind and range; return float values, NaN where invalid."""
    col, unit = spec.name, spec.unit
    v = cells.numbers(col)
    if v is None:
        v = pd.to_numeric(cells.text(col), errors="coerce")
    nan = v.isna()
    bad = nan.copy()
    if nan.any():
        s = cells.text(col)
        missing = _missing_issues(issues, s, nan, col)

        def not_number(i: int) -> str:
            if spec.kind == "flag":
                return f"'{s[i]}' is not 0 or 1"
            comma = " (use '.' as the decimal point)" if "," in s[i] else ""
            return f"'{s[i]}' is not a number{comma}"

        issues.add_rows(nan & ~missing, col, not_number)

    def cell(i: int) -> str:
        return str(cells.text(col)[i])

    inf = ~nan & np.isinf(v)
    issues.add_rows(inf, col, lambda i: f"'{cell(i)}' is not a finite number")
    bad |= inf
    if spec.kind == "int":
        frac = ~bad & (v % 1 != 0)
        issues.add_rows(frac, col, lambda i: f"{cell(i)} is not a whole number")
        bad |= frac
    if spec.kind == "flag":
        flag = ~bad & ~v.isin([0.0, 1.0])
        issues.add_rows(flag, col, lambda i: f"{cell(i)} is not 0 or 1")
        bad |= flag
    else:
        suffix = ": energy cannot be negative" if unit == "kWh" else ""
        if spec.low is not None:
            low = ~bad & (v < spec.low)
            issues.add_rows(low, col, lambda i: f"{cell(i)} is below the minimum {spec.low:g} ({unit}){suffix}")
            bad |= low
        if spec.high is not None:
            high = ~bad & (v > spec.high)
            issues.add_rows(high, col, lambda i: f"{cell(i)} is above the maximum {spec.high:g} ({unit})")
            bad |= high
    return v.where(~bad)


def _check_sequence(issues: _Issues, ts: pd.Series, zone: pd.Series) -> None:
    """Duplicated (timestamp, zone) pairs and, per zone, steps other than 15 minutes.

    Rows with an invalid timestamp or zone (NaT / NaN, already reported) are left out. Steps are not checked
    in zones with an invalid timestamp, nor at all if some zone is blank: a missing step might be that row.
    """
    bad_ts_zones = set(zone[ts.isna() & zone.notna()])
    check_steps = not zone.isna().any()
    keep = (ts.notna() & zone.notna() & ~zone.isin(bad_ts_zones)).to_numpy()
    d = pd.DataFrame({"zone": zone.to_numpy()[keep], "ts": ts.to_numpy()[keep], "pos": np.flatnonzero(keep)})
    d = d.sort_values(["zone", "ts", "pos"], kind="stable").reset_index(drop=True)
    dup = d.duplicated(["zone", "ts"], keep="first").to_numpy()
    if dup.any():
        first = d.groupby(["zone", "ts"], sort=False)["pos"].transform("min").to_numpy()
        mask = np.zeros(len(zone), dtype=bool)
        mask[d["pos"].to_numpy()[dup]] = True
        first_of = dict(zip(d["pos"].to_numpy()[dup], first[dup], strict=True))
        issues.add_rows(
            mask,
            None,
            lambda i: (
                f"duplicate row: zone '{zone[i]}' at {ts[i]:%Y-%m-%d %H:%M} is also on "
                f"{issues.where(int(first_of[i]), i)}"
            ),
        )
    d = d.loc[~dup].reset_index(drop=True)
    same_zone = (d["zone"] == d["zone"].shift()).to_numpy()
    step = d["ts"].diff().to_numpy()
    irregular = same_zone & (step != np.timedelta64(_STEP)) & check_steps
    if irregular.any():
        mask = np.zeros(len(zone), dtype=bool)
        pos = d["pos"].to_numpy()
        mask[pos[irregular]] = True
        prev_of = {int(pos[k]): int(pos[k - 1]) for k in np.flatnonzero(irregular)}

        def message(i: int) -> str:
            p = prev_of[i]
            minutes = (ts[i] - ts[p]) / pd.Timedelta(minutes=1)
            if minutes % STEP_MINUTES == 0:
                n = int(minutes // STEP_MINUTES) - 1
                kind = f"{n} step{'s' if n > 1 else ''} missing"
            else:
                kind = "irregular step"
            return (
                f"zone '{zone[i]}': {minutes:g} min from {ts[p]:%Y-%m-%d %H:%M} ({issues.where(p, i)}) to "
                f"{ts[i]:%Y-%m-%d %H:%M}; expected {STEP_MINUTES}-minute steps ({kind})"
            )

        issues.add_rows(mask, "timestamp", message)


def _sort_order(frame: pd.DataFrame) -> np.ndarray:
    return np.lexsort((frame["timestamp"].to_numpy(), frame["zone"].to_numpy(dtype=str)))


def _range_text(c: Column) -> str:
    if c.kind == "flag":
        return "0 or 1"
    if c.low is not None and c.high is not None:
        return f"{c.low:g} to {c.high:g}"
    if c.low is not None:
        return f">= {c.low:g}"
    if c.high is not None:
        return f"<= {c.high:g}"
    return ""
