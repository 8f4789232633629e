"""The results store: every simulated run, its KPIs, zone results and time series; ground truth; selections.

:class:`ResultsStore` owns the DuckDB schema (:mod:`bsel.store.schema`) and all SQL of bsel. It holds no
connection: each public method is one unit of work that opens the file, runs one transaction with bound
parameters, and closes it again. DuckDB lets only one process at a time hold a database file open
read-write, so keeping every hold short is what lets the Streamlit app, the CLI and one or more running
validations share ``results/bsel.duckdb``. A method that finds the file locked by another process retries
with jittered exponential backoff for up to ``lock_timeout`` seconds (60 s by default) before giving up with
:class:`StoreError`.

Run life cycle
--------------
``start_run`` writes a ``'running'`` row carrying the process id, its start time and the host name.
``finish_run`` writes KPIs, zone results and the time series and flips the status to ``'done'`` in one
transaction: if anything fails none of it is visible and the run stays ``'running'``, for the caller to
``fail_run``. A process that dies between the two leaves its run ``'running'``;
:meth:`ResultsStore.mark_stale_runs` (also called by the reads that list runs) turns such runs on this host
into ``'failed'`` with error ``'process died'``. :meth:`ResultsStore.track_run` wraps the three calls in a
context manager.

Examples
--------
>>> store = ResultsStore(tmp_path / "bsel.duckdb")  # doctest: +SKIP
>>> with store.track_run("validation", "office", "default", config={"days": 2}) as run:  # doctest: +SKIP
...     kpis, zones, series = simulate(...)
...     run.finish(kpis, zones, series)
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import enum
import json
import os
import random
import re
import socket
import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any, TypeVar

import duckdb
import numpy as np
import pandas as pd

from bsel.errors import StoreFailure
from bsel.provenance import code_version as provenance_code_version
from bsel.store import schema as _schema

__all__ = ["NotFoundError", "ResultsStore", "RunHandle", "StoreError"]

T = TypeVar("T")

DEFAULT_PATH = Path("results") / "bsel.duckdb"
PROCESS_DIED = "process died"

_RUN_COLUMNS = (
    "run_id",
    "kind",
    "building",
    "label",
    "controller",
    "status",
    "error",
    "created_at",
    "finished_at",
    "group_id",
    "pid",
    "pid_start",
    "host",
    "code_version",
    "config_json",
)
_PERIOD_RE = re.compile(r"(0[1-9]|1[0-2])-(0[1-9]|[12][0-9]|3[01])")
_CONFLICT_RETRIES = 5


class StoreError(StoreFailure):
    """Any failure of the results store: DuckDB errors (wrapped, with context), invalid input, lock timeouts,
    an unknown schema version."""


class NotFoundError(StoreError, LookupError):
    """The run or selection asked for is not in the store."""


# ----------------------------------------
# helpers


def _utcnow() -> dt.datetime:
    """Naive UTC now, the store's bookkeeping time (``TIMESTAMP`` columns have no zone)."""
    return dt.datetime.now(dt.UTC).replace(tzinfo=None)


def _new_id() -> str:
    """A sortable, unique id: UTC time to the second plus 48 random bits."""
    return f"{_utcnow():%Y%m%d-%H%M%S}-{uuid.uuid4().hex[:12]}"


def _proc_stat(pid: int) -> tuple[str, int] | None:
    """(state, start time in clock ticks) of a Linux process from ``/proc``; ``None`` if there is no such
    process or no ``/proc``."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # the command name may hold spaces and parentheses
    return fields[0], int(fields[19])


def _process_start(pid: int) -> int | None:
    stat = _proc_stat(pid)
    return None if stat is None else stat[1]


def _pid_alive(pid: int, pid_start: int | None) -> bool:
    """Whether the process that started a run is still running on this host.

    A zombie (killed, not yet reaped) counts as dead, and so does a live process whose start time differs from
    the recorded one (the pid was reused).
    """
    if Path("/proc/self/stat").exists():
        stat = _proc_stat(pid)
        if stat is None or stat[0] in ("Z", "X"):
            return False
        return pid_start is None or stat[1] == pid_start
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _json_default(obj: Any) -> Any:
    if isinstance(obj, Path):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, dt.date | dt.datetime | dt.time):
        return obj.isoformat()
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, set | frozenset):
        return sorted(obj, key=repr)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def _to_json(obj: Any, what: str) -> str:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = dataclasses.asdict(obj)
    if not isinstance(obj, Mapping):
        raise StoreError(f"{what} must be a mapping (or a dataclass instance), got {type(obj).__name__}")
    try:
        return json.dumps(obj, sort_keys=True, default=_json_default)
    except (TypeError, ValueError) as exc:
        raise StoreError(f"{what} cannot be stored as JSON: {exc}") from exc


def _require_text(value: Any, name: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise StoreError(f"{name} must be a non-empty string, got {value!r}")
    return value


def _is_lock_error(exc: BaseException) -> bool:
    """The error DuckDB raises when another process holds the file ("Could not set lock on file ...")."""
    text = str(exc).lower()
    return isinstance(exc, duckdb.IOException) and ("could not set lock" in text or "conflicting lock" in text)


def _is_conflict(exc: BaseException) -> bool:
    """A write-write conflict between two transactions of this process (threads sharing the database)."""
    return isinstance(exc, duckdb.TransactionException) and "conflict" in str(exc).lower()


def _frame_columns(
    frame: pd.DataFrame, run_id: str, columns: Mapping[str, str], required: Iterable[str], what: str
) -> pd.DataFrame:
    """Check a caller's frame against the table's columns and return the known columns only.

    A ``run_id`` column is accepted when it holds only ``run_id``; other unknown columns are an error (they
    are typos or data the table cannot hold, not something to drop silently).
    """
    if not isinstance(frame, pd.DataFrame):
        raise StoreError(f"{what} must be a pandas DataFrame, got {type(frame).__name__}")
    cols = [str(c) for c in frame.columns]
    if len(set(cols)) != len(cols):
        raise StoreError(f"{what} has duplicate column names: {cols}")
    if "run_id" in cols:
        other = set(frame["run_id"].dropna().astype(str)) - {run_id}
        if other:
            raise StoreError(f"{what} has rows for other runs {sorted(other)[:5]} (writing run {run_id})")
        cols.remove("run_id")
    unknown = [c for c in cols if c not in columns]
    if unknown:
        raise StoreError(f"{what} has unknown columns {unknown}; allowed: {list(columns)}")
    missing = [c for c in required if c not in cols]
    if missing:
        raise StoreError(f"{what} lacks required columns {missing}")
    for c in cols:
        if columns[c] == "TIMESTAMP" and isinstance(frame[c].dtype, pd.DatetimeTZDtype):
            raise StoreError(f"{what}.{c} is time-zone aware; pass naive local standard time, as in the logs")
    return frame.loc[:, cols]


def _insert_select(table: str, source: str, columns: Mapping[str, str], present: Iterable[str]) -> str:
    """``INSERT INTO table SELECT ?, CAST(...) ... FROM source``: the first parameter is the run id, absent
    columns are NULL of the column's type."""
    present = set(present)
    exprs = [f'CAST("{c}" AS {t})' if c in present else f"CAST(NULL AS {t})" for c, t in columns.items()]
    names = ", ".join(f'"{c}"' for c in columns)
    return f"INSERT INTO {table} (run_id, {names}) SELECT CAST(? AS VARCHAR), {', '.join(exprs)} FROM {source}"


def _digest_pairs(digests: Any) -> tuple[list[str], list[str]]:
    """The (policy ids, digests) of a ``policy_id -> digest`` mapping or of a policy library (anything with
    ``ids`` and ``policy_digests``, e.g. :class:`bsel.policies.PolicyLibrary`)."""
    if hasattr(digests, "ids") and hasattr(digests, "policy_digests"):
        ids, values = list(digests.ids), list(digests.policy_digests)
        if len(ids) != len(values):
            raise StoreError(f"the library has {len(ids)} policy ids but {len(values)} digests")
    elif isinstance(digests, Mapping):
        ids, values = list(digests.keys()), list(digests.values())
    else:
        raise StoreError(
            "digests must be a mapping policy_id -> digest or a policy library, got " + type(digests).__name__
        )
    for pid, digest in zip(ids, values, strict=True):
        if not isinstance(pid, str) or not pid or not isinstance(digest, str) or not digest.strip():
            raise StoreError(f"digests must map policy ids to non-empty digest strings, got {pid!r}: {digest!r}")
    return ids, values


def _digest_join(digests: Any) -> tuple[str, list[Any]]:
    """SQL joining ``ground_truth`` to the (policy_id, policy_digest) pairs of ``digests`` (none for ``None``),
    and its parameters (they come before those of the ``WHERE`` clause). ``NULL`` digests never match."""
    if digests is None:
        return "", []
    ids, values = _digest_pairs(digests)
    sql = (
        " JOIN (SELECT unnest(CAST(? AS VARCHAR[])) AS policy_id, unnest(CAST(? AS VARCHAR[])) AS policy_digest) "
        "AS wanted USING (policy_id, policy_digest)"
    )
    return sql, [ids, values]


# ----------------------------------------


class ResultsStore:
    """The DuckDB results store of bsel.

    Parameters
    ----------
    path : the database file; its folder is created. Default ``results/bsel.duckdb``.
    lock_timeout : seconds to keep retrying while another process holds the file, before :class:`StoreError`.

    Raises
    ------
    StoreError
        If the file cannot be opened, is not a bsel store, or has a schema version this code does not know
        (a newer bsel wrote it). An older version is migrated in place.

    Notes
    -----
    The object holds only the path and settings, so it pickles (to Ray tasks or worker processes) and may be
    shared between threads; every method opens and closes its own connection.
    """

    def __init__(self, path: str | os.PathLike[str] = DEFAULT_PATH, *, lock_timeout: float = 60.0) -> None:
        if not lock_timeout >= 0:
            raise ValueError(f"lock_timeout must be >= 0 seconds, got {lock_timeout!r}")
        self.path = Path(path)
        self.lock_timeout = float(lock_timeout)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(f"cannot create the folder of the results store {self.path}: {exc}") from exc
        self._transaction("open the store", self._ensure_schema)

    def __repr__(self) -> str:
        return f"ResultsStore({str(self.path)!r})"

    # ---------------------------------------- plumbing

    def _open(self, what: str) -> duckdb.DuckDBPyConnection:
        deadline = time.monotonic() + self.lock_timeout
        delay = 0.01
        while True:
            try:
                return duckdb.connect(str(self.path))
            except duckdb.Error as exc:
                if not _is_lock_error(exc):
                    raise StoreError(f"{what}: cannot open the results store {self.path}: {exc}") from exc
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise StoreError(
                        f"{what}: the results store {self.path} stayed locked by another process for "
                        f"{self.lock_timeout:g} s: {exc}"
                    ) from exc
                time.sleep(min(remaining, delay * random.uniform(0.5, 1.5)))
                delay = min(2 * delay, 0.5)

    def _transaction(self, what: str, work: Callable[[duckdb.DuckDBPyConnection], T]) -> T:
        """Run ``work(con)`` in one transaction on a fresh connection, closed afterwards.

        DuckDB errors become :class:`StoreError` naming ``what``; a write-write conflict with another thread
        of this process is retried (the rolled-back work is run again from scratch).
        """
        for attempt in range(_CONFLICT_RETRIES):
            con = self._open(what)
            try:
                con.execute("BEGIN TRANSACTION")
                try:
                    result = work(con)
                    con.execute("COMMIT")
                except BaseException:
                    with suppress(duckdb.Error):
                        con.execute("ROLLBACK")
                    raise
                return result
            except duckdb.Error as exc:
                if _is_conflict(exc) and attempt + 1 < _CONFLICT_RETRIES:
                    time.sleep(0.01 * 2**attempt * random.uniform(0.5, 1.5))
                    continue
                raise StoreError(f"{what} failed on {self.path}: {exc}") from exc
            finally:
                con.close()
        raise AssertionError("unreachable")  # pragma: no cover

    @staticmethod
    def _ensure_schema(con: duckdb.DuckDBPyConnection) -> None:
        tables = {
            r[0]
            for r in con.execute(
                "SELECT table_name FROM duckdb_tables() "
                "WHERE database_name = current_database() AND schema_name = 'main'"
            ).fetchall()
        }
        target = _schema.SCHEMA_VERSION
        if "schema_version" not in tables:
            if tables:
                raise StoreError(
                    f"not a bsel results store: it has tables {sorted(tables)} but no schema_version table"
                )
            for statement in _schema.CREATE_STATEMENTS:
                con.execute(statement)
            con.execute("INSERT INTO schema_version VALUES (?, ?)", [target, _utcnow()])
            return
        version = con.execute("SELECT max(version) FROM schema_version").fetchone()[0]
        if version is None or version < 1:
            raise StoreError(f"the results store has an unknown schema version {version!r}")
        if version > target:
            raise StoreError(
                f"the results store has schema version {version}, newer than this bsel's {target}: "
                "it was written by a newer bsel; upgrade bsel or use another file"
            )
        for v in range(version, target):
            if v not in _schema.MIGRATIONS:
                raise StoreError(f"no migration from schema version {v} to {v + 1}")
            for statement in _schema.MIGRATIONS[v]:
                con.execute(statement)
            con.execute("INSERT INTO schema_version VALUES (?, ?)", [v + 1, _utcnow()])

    def schema_version(self) -> int:
        """The schema version of the file (equal to :data:`bsel.store.SCHEMA_VERSION` once opened)."""
        return self._transaction(
            "read the schema version",
            lambda con: int(con.execute("SELECT max(version) FROM schema_version").fetchone()[0]),
        )

    @staticmethod
    def _status(con: duckdb.DuckDBPyConnection, run_id: str) -> str:
        row = con.execute("SELECT status FROM runs WHERE run_id = ?", [run_id]).fetchone()
        if row is None:
            raise NotFoundError(f"no run {run_id!r} in the results store")
        return row[0]

    @staticmethod
    def _mark_stale(con: duckdb.DuckDBPyConnection) -> list[str]:
        rows = con.execute(
            "SELECT run_id, pid, pid_start FROM runs WHERE status = 'running' AND host = ? AND pid IS NOT NULL",
            [socket.gethostname()],
        ).fetchall()
        dead = [run_id for run_id, pid, pid_start in rows if not _pid_alive(pid, pid_start)]
        if dead:
            con.execute(
                "UPDATE runs SET status = 'failed', error = ?, finished_at = ? "
                "WHERE status = 'running' AND list_contains(CAST(? AS VARCHAR[]), run_id)",
                [PROCESS_DIED, _utcnow(), dead],
            )
        return sorted(dead)

    # ---------------------------------------- runs

    def start_run(
        self,
        kind: str,
        building: str,
        controller: str,
        config: Mapping[str, Any] | Any,
        label: str | None = None,
        group_id: str | None = None,
        *,
        run_id: str | None = None,
        code_version: str | None = None,
    ) -> str:
        """Record the start of a simulated run; returns its ``run_id``.

        Parameters
        ----------
        kind : ``'validation'``, ``'ground_truth'``, ``'rotation'``, ``'seasonality'``, ...
        building : the building the run simulates.
        controller : ``'default'``, ``'selected'``, ``'policy:<id>'``, ...
        config : the run's full configuration (a mapping or a dataclass instance), stored as JSON.
        label : free text for the app.
        group_id : ties runs together (the default and selected runs of one validation).
        run_id : an id to use instead of a fresh one (it must be new).
        code_version : defaults to ``bsel.__version__`` plus the git commit of the checkout.
        """
        run_id = _new_id() if run_id is None else _require_text(run_id, "run_id")
        params = [
            run_id,
            _require_text(kind, "kind"),
            _require_text(building, "building"),
            label,
            _require_text(controller, "controller"),
            _to_json(config, "config"),
            os.getpid(),
            _process_start(os.getpid()),
            socket.gethostname(),
            _utcnow(),
            code_version or provenance_code_version(),
            group_id,
        ]
        self._transaction(
            f"start run {run_id}",
            lambda con: con.execute(
                "INSERT INTO runs (run_id, kind, building, label, controller, config_json, status, pid, "
                "pid_start, host, created_at, code_version, group_id) "
                "VALUES (?, ?, ?, ?, ?, ?, 'running', ?, ?, ?, ?, ?, ?)",
                params,
            ),
        )
        return run_id

    def finish_run(
        self,
        run_id: str,
        kpis: Mapping[str, float | None],
        zone_results: pd.DataFrame,
        timeseries: pd.DataFrame | None = None,
    ) -> None:
        """Store a run's results and mark it ``'done'``, all in one transaction.

        Parameters
        ----------
        run_id : a ``'running'`` run.
        kpis : KPI name -> value, names from :data:`bsel.store.schema.KPI_COLUMNS` (absent ones are NULL).
        zone_results : one row per zone, columns from :data:`bsel.store.schema.ZONE_RESULT_COLUMNS` (``zone``
            required).
        timeseries : one row per (step, zone), columns from :data:`bsel.store.schema.TIMESERIES_COLUMNS`
            (``timestamp`` and ``zone`` required; timestamps naive local standard time, strings or datetimes).

        Raises
        ------
        StoreError
            On invalid input (before anything is written) or any database error; nothing of the call is then
            visible and the run is still ``'running'``: the caller should :meth:`fail_run` it.
        NotFoundError
            If there is no such run.
        """
        if "heating_kwh" in kpis and "energy_accounting" not in kpis:
            kpis = {**kpis, "energy_accounting": _schema.ENERGY_ACCOUNTING}
        unknown = sorted(set(kpis) - set(_schema.KPI_COLUMNS))
        if unknown:
            raise StoreError(f"unknown KPI names {unknown}; allowed: {list(_schema.KPI_COLUMNS)}")
        try:
            kpi_values = [None if kpis.get(k) is None else float(kpis[k]) for k in _schema.KPI_COLUMNS]
        except (TypeError, ValueError) as exc:
            raise StoreError(f"KPI values must be numbers: {exc}") from exc
        zones = _frame_columns(
            zone_results, run_id, _schema.ZONE_RESULT_COLUMNS, _schema.ZONE_RESULT_REQUIRED, "zone_results"
        )
        if zones["zone"].isna().any() or zones["zone"].duplicated().any():
            raise StoreError("zone_results must have one row per zone, with no missing zone names")
        series = None
        if timeseries is not None:
            series = _frame_columns(
                timeseries, run_id, _schema.TIMESERIES_COLUMNS, _schema.TIMESERIES_REQUIRED, "timeseries"
            )

        def work(con: duckdb.DuckDBPyConnection) -> None:
            status = self._status(con, run_id)
            if status != "running":
                raise StoreError(f"run {run_id} is {status!r}, not 'running': its results cannot be stored")
            con.execute(
                f"INSERT INTO run_kpis (run_id, {', '.join(_schema.KPI_COLUMNS)}) "
                f"VALUES (?{', ?' * len(_schema.KPI_COLUMNS)})",
                [run_id, *kpi_values],
            )
            for table, frame, columns in (
                ("zone_results", zones, _schema.ZONE_RESULT_COLUMNS),
                ("timeseries", series, _schema.TIMESERIES_COLUMNS),
            ):
                if frame is None or frame.empty:
                    continue
                con.register("_bsel_frame", frame)
                try:
                    con.execute(_insert_select(table, "_bsel_frame", columns, frame.columns), [run_id])
                finally:  # after a failed statement the transaction is aborted and this raises too
                    with suppress(duckdb.Error):
                        con.unregister("_bsel_frame")
            con.execute(
                "UPDATE runs SET status = 'done', error = NULL, finished_at = ? WHERE run_id = ?",
                [_utcnow(), run_id],
            )

        self._transaction(f"finish run {run_id}", work)

    def fail_run(self, run_id: str, error: str) -> None:
        """Mark a run ``'failed'`` with an error message (a failed run may be failed again: the message is
        replaced). A ``'done'`` run cannot be failed."""

        def work(con: duckdb.DuckDBPyConnection) -> None:
            if self._status(con, run_id) == "done":
                raise StoreError(f"run {run_id} is already 'done'")
            con.execute(
                "UPDATE runs SET status = 'failed', error = ?, finished_at = ? WHERE run_id = ?",
                [str(error), _utcnow(), run_id],
            )

        self._transaction(f"fail run {run_id}", work)

    @contextmanager
    def track_run(
        self,
        kind: str,
        building: str,
        controller: str,
        config: Mapping[str, Any] | Any,
        label: str | None = None,
        group_id: str | None = None,
    ) -> Iterator[RunHandle]:
        """``start_run`` on entry; the block calls ``handle.finish(kpis, zone_results, timeseries)``.

        If the block raises (``finish`` included), the run is failed with the exception's type and message and
        the exception propagates; if it ends without calling ``finish``, the run is failed with
        ``'ended without results'``.
        """
        handle = RunHandle(self, self.start_run(kind, building, controller, config, label, group_id))
        try:
            yield handle
        except BaseException as exc:
            with suppress(StoreError):
                self.fail_run(handle.run_id, f"{type(exc).__name__}: {exc}")
            raise
        if not handle.finished:
            self.fail_run(handle.run_id, "ended without results")

    def mark_stale_runs(self) -> list[str]:
        """Fail the runs left ``'running'`` on this host whose process is gone (error ``'process died'``).

        Returns the ids of the runs it failed. Runs started on other hosts are left alone: their processes
        cannot be checked from here.
        """
        return self._transaction("mark stale runs", self._mark_stale)

    def list_runs(
        self,
        kind: str | None = None,
        building: str | None = None,
        status: str | None = None,
        group_id: str | None = None,
    ) -> pd.DataFrame:
        """The runs, newest first, optionally filtered; stale runs are marked failed first.

        Returns a frame with the columns of the ``runs`` table (``config_json`` as text).
        """
        if status is not None and status not in _schema.RUN_STATUSES:
            raise StoreError(f"status must be one of {_schema.RUN_STATUSES}, got {status!r}")
        where, params = [], []
        for name, value in (
            ("kind", kind),
            ("building", building),
            ("status", status),
            ("group_id", group_id),
        ):
            if value is not None:
                where.append(f"{name} = ?")
                params.append(value)
        sql = (
            f"SELECT {', '.join(_RUN_COLUMNS)} FROM runs"
            + (f" WHERE {' AND '.join(where)}" if where else "")
            + " ORDER BY created_at DESC, run_id DESC"
        )

        def work(con: duckdb.DuckDBPyConnection) -> pd.DataFrame:
            self._mark_stale(con)
            return con.execute(sql, params).fetchdf()

        return self._transaction("list runs", work)

    def get_run(self, run_id: str) -> dict[str, Any]:
        """One run as a dict: the ``runs`` columns, ``config`` (the parsed ``config_json``) and ``kpis`` (a
        dict, or ``None`` until the run is done). Stale runs are marked failed first."""

        def work(con: duckdb.DuckDBPyConnection) -> dict[str, Any]:
            self._mark_stale(con)
            row = con.execute(f"SELECT {', '.join(_RUN_COLUMNS)} FROM runs WHERE run_id = ?", [run_id]).fetchone()
            if row is None:
                raise NotFoundError(f"no run {run_id!r} in the results store")
            kpi_row = con.execute(
                f"SELECT {', '.join(_schema.KPI_COLUMNS)} FROM run_kpis WHERE run_id = ?", [run_id]
            ).fetchone()
            run = dict(zip(_RUN_COLUMNS, row, strict=True))
            run["config"] = json.loads(run["config_json"])
            run["kpis"] = None if kpi_row is None else dict(zip(_schema.KPI_COLUMNS, kpi_row, strict=True))
            return run

        return self._transaction(f"read run {run_id}", work)

    def kpis(self, run_ids: Iterable[str] | str) -> pd.DataFrame:
        """KPIs of the given runs, in the order given: ``run_id, building, controller, label, group_id`` and
        the KPI columns. Runs without KPIs (not done, or unknown) have no row."""
        ids = [run_ids] if isinstance(run_ids, str) else list(run_ids)
        sql = (
            "SELECT k.run_id, r.building, r.controller, r.label, r.group_id, "
            f"{', '.join('k.' + c for c in _schema.KPI_COLUMNS)} "
            "FROM run_kpis k JOIN runs r USING (run_id) WHERE list_contains(CAST(? AS VARCHAR[]), k.run_id)"
        )
        frame = self._transaction("read KPIs", lambda con: con.execute(sql, [ids]).fetchdf())
        order = {run_id: i for i, run_id in enumerate(dict.fromkeys(ids))}
        return frame.sort_values("run_id", key=lambda s: s.map(order)).reset_index(drop=True)

    def zone_results(self, run_id: str) -> pd.DataFrame:
        """The zone results of a run, one row per zone, sorted by zone."""
        names = ", ".join(f'"{c}"' for c in _schema.ZONE_RESULT_COLUMNS)

        def work(con: duckdb.DuckDBPyConnection) -> pd.DataFrame:
            self._status(con, run_id)
            return con.execute(f"SELECT {names} FROM zone_results WHERE run_id = ? ORDER BY zone", [run_id]).fetchdf()

        return self._transaction(f"read zone results of {run_id}", work)

    def timeseries(self, run_id: str, zone: str | None = None) -> pd.DataFrame:
        """The time series of a run (optionally one zone), sorted by zone then timestamp."""
        names = ", ".join(f'"{c}"' for c in _schema.TIMESERIES_COLUMNS)
        sql = f"SELECT {names} FROM timeseries WHERE run_id = ?"
        params: list[Any] = [run_id]
        if zone is not None:
            sql += " AND zone = ?"
            params.append(zone)
        sql += ' ORDER BY zone, "timestamp"'

        def work(con: duckdb.DuckDBPyConnection) -> pd.DataFrame:
            self._status(con, run_id)
            return con.execute(sql, params).fetchdf()

        return self._transaction(f"read the time series of {run_id}", work)

    def delete_run(self, run_id: str, *, force: bool = False) -> None:
        """Delete a run with its KPIs, zone results, time series and the ground-truth values it produced.

        A run still ``'running'`` (with a live process) is refused unless ``force``.
        """

        def work(con: duckdb.DuckDBPyConnection) -> None:
            self._mark_stale(con)
            if self._status(con, run_id) == "running" and not force:
                raise StoreError(f"run {run_id} is still running; pass force=True to delete it anyway")
            for table in ("timeseries", "zone_results", "run_kpis", "ground_truth", "runs"):
                con.execute(f"DELETE FROM {table} WHERE run_id = ?", [run_id])

        self._transaction(f"delete run {run_id}", work)

    # ---------------------------------------- ground truth

    @staticmethod
    def _check_period(period_start: str, days: int, protocol: str, reward: str) -> None:
        if not isinstance(period_start, str) or not _PERIOD_RE.fullmatch(period_start):
            raise StoreError(f"period_start must be 'MM-DD', got {period_start!r}")
        if isinstance(days, bool) or not isinstance(days, int | np.integer) or days <= 0:
            raise StoreError(f"days must be a positive integer, got {days!r}")
        if protocol not in _schema.GT_PROTOCOLS:
            raise StoreError(f"protocol must be one of {_schema.GT_PROTOCOLS}, got {protocol!r}")
        if reward not in _schema.GT_REWARDS:
            raise StoreError(f"reward must be one of {_schema.GT_REWARDS}, got {reward!r}")

    def put_ground_truth(self, rows: pd.DataFrame) -> int:
        """Insert or replace ground-truth values; returns the number of rows written.

        ``rows`` has the columns of :data:`bsel.store.schema.GROUND_TRUTH_COLUMNS` (``run_id`` optional):
        ``value`` is minus the zone's energy (kWh) over the period, ``policy_digest`` the content digest of the
        weights that produced it (:attr:`bsel.policies.PolicyLibrary.policy_digests`). A row whose key
        (building, period_start, days, protocol, reward, policy_id, policy_digest, zone) exists replaces its
        ``value`` and ``run_id``; a value of the same policy id under another digest (other weights) is kept
        beside it. Duplicate keys within ``rows`` are an error.
        """
        if not isinstance(rows, pd.DataFrame):
            raise StoreError(f"rows must be a pandas DataFrame, got {type(rows).__name__}")
        required = [c for c in _schema.GROUND_TRUTH_COLUMNS if c != "run_id"]
        unknown = [c for c in rows.columns if c not in _schema.GROUND_TRUTH_COLUMNS]
        missing = [c for c in required if c not in rows.columns]
        if unknown or missing:
            raise StoreError(f"ground truth rows: unknown columns {unknown}, missing columns {missing}")
        if rows.empty:
            return 0
        if rows[required].isna().any().any():
            raise StoreError("ground truth rows have missing values (only run_id may be missing)")
        bad = rows["policy_digest"].map(lambda d: not isinstance(d, str) or not d.strip())
        if bad.any():
            example = rows.loc[bad, "policy_digest"].iloc[0]
            raise StoreError(f"ground truth rows: policy_digest must be a non-empty string, got {example!r}")
        for key, _ in rows.groupby(["period_start", "days", "protocol", "reward"], sort=False):
            self._check_period(*key)
        dup = rows.duplicated(list(_schema.GROUND_TRUTH_KEY))
        if dup.any():
            first = rows.loc[dup, list(_schema.GROUND_TRUTH_KEY)].iloc[0].to_dict()
            raise StoreError(f"ground truth rows repeat a key ({int(dup.sum())} duplicates), e.g. {first}")
        frame = rows.loc[:, [c for c in _schema.GROUND_TRUTH_COLUMNS if c in rows.columns]]
        names = ", ".join(_schema.GROUND_TRUTH_COLUMNS)
        exprs = ", ".join(
            f"CAST({c} AS {t})" if c in frame.columns else f"CAST(NULL AS {t})"
            for c, t in _schema.GROUND_TRUTH_COLUMNS.items()
        )
        sql = (
            f"INSERT INTO ground_truth ({names}) SELECT {exprs} FROM _bsel_gt "
            f"ON CONFLICT ({', '.join(_schema.GROUND_TRUTH_KEY)}) "
            "DO UPDATE SET value = excluded.value, run_id = excluded.run_id"
        )

        def work(con: duckdb.DuckDBPyConnection) -> int:
            con.register("_bsel_gt", frame)
            try:
                con.execute(sql)
            finally:
                with suppress(duckdb.Error):
                    con.unregister("_bsel_gt")
            return len(frame)

        return self._transaction("store ground truth", work)

    def ground_truth(
        self,
        building: str,
        period_start: str,
        days: int,
        protocol: str,
        reward: str,
        digests: Mapping[str, str] | Any | None = None,
    ) -> pd.DataFrame:
        """The true values of one evaluation setting: ``policy_id, zone, value, run_id, policy_digest``, sorted
        by zone, policy and digest.

        Parameters
        ----------
        building, period_start, days, protocol, reward : the setting.
        digests : a mapping ``policy_id -> digest`` or a policy library (its ids and
            :attr:`~bsel.policies.PolicyLibrary.policy_digests`): only the values of those policies with exactly
            those weights are returned, at most one row per (policy, zone). ``None`` returns every stored value,
            of every version of the weights (several rows per (policy, zone) are then possible, and values from
            before schema version 2 have a ``NULL`` digest): for inspection, not for metrics.
        """
        self._check_period(period_start, days, protocol, reward)
        join, params = _digest_join(digests)
        sql = (
            f"SELECT policy_id, zone, value, run_id, policy_digest FROM ground_truth{join} WHERE building = ? "
            "AND period_start = ? AND days = ? AND protocol = ? AND reward = ? "
            "ORDER BY zone, policy_id, policy_digest NULLS FIRST"
        )
        params += [building, period_start, int(days), protocol, reward]
        return self._transaction("read ground truth", lambda con: con.execute(sql, params).fetchdf())

    def has_ground_truth(
        self,
        building: str,
        period_start: str,
        days: int,
        protocol: str,
        reward: str,
        digests: Mapping[str, str] | Any | None = None,
    ) -> set[tuple[str, str]]:
        """The (policy_id, zone) pairs that already have a value in this setting: what a sweep can skip.

        With ``digests`` (as in :meth:`ground_truth`) only values of those weights count, so a sweep of a
        retrained library skips nothing that the old weights produced.
        """
        frame = self.ground_truth(building, period_start, days, protocol, reward, digests)
        return set(zip(frame["policy_id"], frame["zone"], strict=True))

    def list_ground_truth(
        self, building: str | None = None, digests: Mapping[str, str] | Any | None = None
    ) -> pd.DataFrame:
        """The stored ground-truth settings with their sizes: ``building, period_start, days, protocol,
        reward, n_policies, n_zones, n_values``.

        With ``digests`` (as in :meth:`ground_truth`) only the values of those weights are counted, and settings
        without any are left out: what a library at hand can be measured against. Without, every value counts
        (``n_values`` then includes other versions of a policy's weights).
        """
        join, params = _digest_join(digests)
        sql = (
            "SELECT building, period_start, days, protocol, reward, count(DISTINCT policy_id) AS n_policies, "
            f"count(DISTINCT zone) AS n_zones, count(*) AS n_values FROM ground_truth{join}"
            + (" WHERE building = ?" if building is not None else "")
            + " GROUP BY ALL ORDER BY ALL"
        )
        params += [] if building is None else [building]
        return self._transaction("list ground truth", lambda con: con.execute(sql, params).fetchdf())

    # ---------------------------------------- selections

    def save_selection(
        self,
        building: str,
        options: Mapping[str, Any] | Any,
        result: Mapping[str, Any] | Any,
        selection_id: str | None = None,
    ) -> str:
        """Store a selection (its options and result, as JSON); returns its id."""
        selection_id = _new_id() if selection_id is None else _require_text(selection_id, "selection_id")
        params = [
            selection_id,
            _require_text(building, "building"),
            _utcnow(),
            _to_json(options, "options"),
            _to_json(result, "result"),
        ]
        self._transaction(
            f"save selection {selection_id}",
            lambda con: con.execute("INSERT INTO selections VALUES (?, ?, ?, ?, ?)", params),
        )
        return selection_id

    def list_selections(self, building: str | None = None) -> pd.DataFrame:
        """The stored selections, newest first: ``selection_id, building, created_at, options_json``."""
        sql = "SELECT selection_id, building, created_at, options_json FROM selections"
        params = []
        if building is not None:
            sql += " WHERE building = ?"
            params.append(building)
        sql += " ORDER BY created_at DESC, selection_id DESC"
        return self._transaction("list selections", lambda con: con.execute(sql, params).fetchdf())

    def get_selection(self, selection_id: str) -> dict[str, Any]:
        """One selection: ``selection_id, building, created_at, options, result`` (parsed JSON)."""

        def work(con: duckdb.DuckDBPyConnection) -> dict[str, Any]:
            row = con.execute(
                "SELECT selection_id, building, created_at, options_json, result_json FROM selections "
                "WHERE selection_id = ?",
                [selection_id],
            ).fetchone()
            if row is None:
                raise NotFoundError(f"no selection {selection_id!r} in the results store")
            return {
                "selection_id": row[0],
                "building": row[1],
                "created_at": row[2],
                "options": json.loads(row[3]),
                "result": json.loads(row[4]),
            }

        return self._transaction(f"read selection {selection_id}", work)


@dataclasses.dataclass
class RunHandle:
    """The run of a :meth:`ResultsStore.track_run` block."""

    store: ResultsStore
    run_id: str
    finished: bool = False

    def finish(
        self,
        kpis: Mapping[str, float | None],
        zone_results: pd.DataFrame,
        timeseries: pd.DataFrame | None = None,
    ) -> None:
        """:meth:`ResultsStore.finish_run` for this run."""
        self.store.finish_run(self.run_id, kpis, zone_results, timeseries)
        self.finished = True
