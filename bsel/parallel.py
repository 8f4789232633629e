"""Parallel execution of independent tasks: local processes, a local Ray, or a Ray cluster by address.

Every stage that runs many simulations (training, the guard, the refinement, references, ground truth, studies)
runs them through this module; it imports no other part of bsel.

- :func:`ray_session` starts a local Ray quietly and robustly (``num_cpus=workers``, no dashboard, worker logs
  not forwarded, usage statistics off, bound to 127.0.0.1, so it works on a machine without network), or joins
  a cluster with ``address=...``; it leaves an already running Ray alone (a test fixture, a notebook) and shuts
  down only what it started.
- :func:`run_parallel` maps a module-level function over items as ``@ray.remote(num_cpus=1)`` tasks, keeps at
  most ``max_in_flight`` submitted (so the bookkeeping of "running" runs in the store matches what runs), shows
  a tqdm bar over finished tasks, and calls the driver-side ``on_submit`` / ``on_done`` / ``on_error``
  callbacks as tasks start and complete: results are written to the store by the driver, one transaction each,
  as they arrive. :func:`local_parallel` does the same in this process; :func:`execute` picks one of the two.
- **A cluster**: ``address`` (``--ray-address``), else the ``RAY_ADDRESS`` environment variable, names a running
  cluster. Nothing assumes a shared file system: the model and weather files a task's building names travel
  through Ray's object store (:func:`ship_files`), policies travel inside the tasks, and results come back to
  the driver, which alone writes the store. A task whose node dies is run again on another node
  (:data:`TASK_RETRIES`); the driver sees one result per task.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import logging
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "SweepError",
    "execute",
    "execute_in_order",
    "fail_stored_run",
    "local_parallel",
    "ray_init",
    "ray_session",
    "run_parallel",
    "ship_files",
]

#: Times a task is run again when its node or worker process dies (errors of the task itself are not retried).
TASK_RETRIES = 3

#: Object store of a local Ray (tasks return KPIs and per-zone frames, a few kB each).
OBJECT_STORE_BYTES = 512 * 1024**2


class SweepError(RuntimeError):
    """Some tasks of a sweep failed; ``failures`` lists ``(item, exception)``; the others completed."""

    def __init__(self, message: str, failures: list[tuple[Any, BaseException]]):
        super().__init__(message)
        self.failures = failures


def ray_init(workers: int | None = None, address: str | None = None, *, retries: int = 2) -> bool:
    """Start (or join) Ray unless it is running; returns whether this call started it.

    Parameters
    ----------
    workers : CPUs of a local Ray (one simulation each); default: all cores.
    address : ``"auto"`` or ``"ray://host:port"`` / ``"host:port"`` of a running cluster (``--ray-address``).
    retries : attempts before giving up (a local start can race with a stale session's sockets).
    """
    import ray

    if ray.is_initialized():
        return False
    address = address or os.environ.get("RAY_ADDRESS") or None
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no network: never try to report usage
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    kwargs: dict[str, Any] = {
        "include_dashboard": False,
        "log_to_driver": False,
        "logging_level": logging.ERROR,
        "ignore_reinit_error": True,
    }
    if address is None:
        workers = max(1, int(workers or os.cpu_count() or 1))
        kwargs.update(
            num_cpus=workers,
            num_gpus=0,
            _node_ip_address="127.0.0.1",
            object_store_memory=OBJECT_STORE_BYTES,
        )
    else:
        kwargs["address"] = address
    error: BaseException | None = None
    for attempt in range(max(1, retries)):
        try:
            with _quiet_stderr():
                ray.init(**kwargs)
            return True
        except Exception as exc:  # noqa: BLE001 - retried, then re-raised with context
            error = exc
            with contextlib.suppress(Exception):
                ray.shutdown()
            time.sleep(1.0 + attempt)
    where = f"the Ray cluster at {address}" if address else f"a local Ray with {workers} worker(s)"
    raise RuntimeError(f"could not start {where}: {type(error).__name__}: {error}") from error


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """Silence C++-level start-up chatter of Ray (written straight to file descriptor 2)."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # pytest capture, notebooks
        yield
        return
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), fd)
            try:
                yield
            finally:
                os.dup2(saved, fd)
    finally:
        os.close(saved)


@contextlib.contextmanager
def ray_session(workers: int | None = None, address: str | None = None) -> Iterator[dict[str, Any]]:
    """``with ray_session(2): ...``: Ray for the block; shut down at the end only if the block started it.

    Yields ``{"started": bool, "cpus": float}``.
    """
    import ray

    started = ray_init(workers, address)
    try:
        yield {"started": started, "cpus": float(ray.cluster_resources().get("CPU", workers or 1))}
    finally:
        if started:
            ray.shutdown()


#: Where a worker keeps the files shipped to it (model, weather), by content digest.
SHIPPED_FILES_DIR = Path(tempfile.gettempdir()) / "bsel-shipped"


def ship_files(items: Sequence[Any]) -> dict[str, tuple[str, Any]]:
    """The files the items' building specs name (``item.spec.model_path`` / ``weather_path``), each put once
    into Ray's object store: path -> (SHA-256, object ref). Workers on other machines need no shared file system:
    :func:`_call` reads them from :data:`SHIPPED_FILES_DIR`, where the first task on a machine writes them."""
    import ray

    shipped: dict[str, tuple[str, Any]] = {}
    for item in items:
        spec = getattr(item, "spec", None)
        for attr in ("model_path", "weather_path"):
            path = getattr(spec, attr, None)
            if path is None or str(path) in shipped:
                continue
            data = Path(path).read_bytes()
            shipped[str(path)] = (hashlib.sha256(data).hexdigest(), ray.put(data))
    return shipped


def _local_copy(path: str, digest: str, ref: Any) -> Path:
    """The shipped file in this worker's cache (written once per content and machine): a task reads the content
    the driver shipped, whether or not this machine has a file at the driver's path."""
    import ray

    copy = SHIPPED_FILES_DIR / digest[:16] / Path(path).name
    if not copy.is_file():
        copy.parent.mkdir(parents=True, exist_ok=True)
        tmp = copy.with_name(copy.name + f".{os.getpid()}.tmp")
        tmp.write_bytes(ray.get(ref))
        tmp.replace(copy)
    return copy


def _relocate(item: Any, shipped: Mapping[str, tuple[str, Any]]) -> Any:
    """The item with its spec's files where this worker has them (see :func:`ship_files`)."""
    spec = getattr(item, "spec", None)
    if not shipped or spec is None or not dataclasses.is_dataclass(item) or not dataclasses.is_dataclass(spec):
        return item
    moved = {}
    for attr in ("model_path", "weather_path"):
        path = getattr(spec, attr, None)
        if path is not None and str(path) in shipped:
            moved[attr] = _local_copy(str(path), *shipped[str(path)])
    return dataclasses.replace(item, spec=dataclasses.replace(spec, **moved)) if moved else item


def _call(fn: Callable[..., Any], item: Any, shipped: Mapping[str, tuple[str, Any]] | None = None) -> Any:
    return fn(_relocate(item, shipped or {}))


_REMOTE = None


def _remote():
    global _REMOTE
    if _REMOTE is None:
        import ray

        # a task whose node dies (a machine lost mid-sweep) runs again elsewhere; an error of the task itself
        # (an EnergyPlus failure) is not retried
        _REMOTE = ray.remote(num_cpus=1, max_retries=TASK_RETRIES, retry_exceptions=False)(_call)
    return _REMOTE


def _raise_failures(failures: list[tuple[Any, BaseException]], n_items: int) -> None:
    """Raise one :class:`SweepError` for the failed tasks of a sweep (nothing when none failed)."""
    if failures:
        first = failures[0][1]
        raise SweepError(
            f"{len(failures)} of {n_items} task(s) failed; first: {type(first).__name__}: {first}", failures
        )


def fail_stored_run(store, failures: list | None = None):
    """An ``on_error`` callback for :func:`execute` that marks the task's stored run failed with the error
    (``run_id`` is what ``on_submit`` returned; nothing without a store) and, given ``failures``, appends
    ``(task.key, message)`` to it."""

    def on_error(task, exc: BaseException, run_id) -> None:
        message = f"{type(exc).__name__}: {exc}"
        if failures is not None:
            failures.append((task.key, message))
        if store is not None and run_id is not None:
            store.fail_run(run_id, message)

    return on_error


def _progress_bar(total: int, desc: str, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="run", disable=not enabled, file=sys.stderr, dynamic_ncols=True)


def run_parallel(
    fn: Callable[[Any], Any],
    items: Iterable[Any],
    *,
    workers: int | None = None,
    ray_address: str | None = None,
    on_submit: Callable[[Any], Any] | None = None,
    on_done: Callable[[Any, Any, Any], None] | None = None,
    on_error: Callable[[Any, BaseException, Any], None] | None = None,
    progress: bool = True,
    desc: str = "simulations",
    max_in_flight: int | None = None,
    raise_errors: bool = True,
) -> list[tuple[Any, Any]]:
    """Run ``fn(item)`` for every item as Ray tasks (one CPU each); driver-side callbacks as they complete.

    Parameters
    ----------
    fn : a module-level (importable) function; it runs in Ray worker processes.
    items : picklable arguments, one task each.
    workers, ray_address : see :func:`ray_init` (an already running Ray is used as is).
    on_submit : ``on_submit(item) -> token`` just before the task is submitted (e.g. ``store.start_run``).
    on_done : ``on_done(item, result, token)`` in the driver when the task finished.
    on_error : ``on_error(item, exception, token)`` when it raised (or its worker died).
    progress : show a tqdm bar over finished tasks (stderr).
    max_in_flight : tasks submitted at once (default: twice the cluster's CPUs).
    raise_errors : raise :class:`SweepError` at the end if any task failed (after all others finished).
    Large shared inputs (a whole library for selection chains) are best ``ray.put`` once by the caller and
    passed as object refs inside the items.

    Returns
    -------
    list of (item, result or exception), in completion order.
    """
    import ray

    items = list(items)
    out: list[tuple[Any, Any]] = []
    failures: list[tuple[Any, BaseException]] = []
    if not items:
        return out
    with ray_session(workers, ray_address) as info:
        limit = max_in_flight or max(1, int(2 * info["cpus"]))
        remote = _remote()
        shipped = ship_files(items)
        pending: dict[Any, tuple[Any, Any]] = {}
        queue = iter(items)
        bar = _progress_bar(len(items), desc, progress)
        try:
            exhausted = False
            while pending or not exhausted:
                while not exhausted and len(pending) < limit:
                    try:
                        item = next(queue)
                    except StopIteration:
                        exhausted = True
                        break
                    token = on_submit(item) if on_submit is not None else None
                    pending[remote.remote(fn, item, shipped)] = (item, token)
                if not pending:
                    break
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    item, token = pending.pop(ref)
                    try:
                        result = ray.get(ref)
                    except Exception as exc:  # noqa: BLE001 - a task's failure is reported, the sweep goes on
                        cause = getattr(exc, "cause", None) or exc
                        failures.append((item, cause))
                        out.append((item, cause))
                        if on_error is not None:
                            on_error(item, cause, token)
                    else:
                        out.append((item, result))
                        if on_done is not None:
                            on_done(item, result, token)
                    bar.update(1)
        except BaseException as exc:  # interrupted (Ctrl-C) or a callback failed: the runs in flight are failed
            for ref, (item, token) in pending.items():
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
                if on_error is not None:
                    with contextlib.suppress(Exception):
                        on_error(item, exc if isinstance(exc, Exception) else RuntimeError("interrupted"), token)
            raise
        finally:
            bar.close()
    if raise_errors:
        _raise_failures(failures, len(items))
    return out


def local_parallel(
    fn: Callable[[Any], Any],
    items: Iterable[Any],
    *,
    on_submit=None,
    on_done=None,
    on_error=None,
    progress: bool = True,
    desc: str = "simulations",
    raise_errors: bool = True,
) -> list[tuple[Any, Any]]:
    """:func:`run_parallel`'s contract in this process, one item after another (``workers=0``: no Ray)."""
    items = list(items)
    out, failures = [], []
    bar = _progress_bar(len(items), desc, progress)
    try:
        for item in items:
            token = on_submit(item) if on_submit is not None else None
            try:
                result = fn(item)
            except Exception as exc:  # noqa: BLE001
                failures.append((item, exc))
                out.append((item, exc))
                if on_error is not None:
                    on_error(item, exc, token)
            else:
                out.append((item, result))
                if on_done is not None:
                    on_done(item, result, token)
            bar.update(1)
    finally:
        bar.close()
    if raise_errors:
        _raise_failures(failures, len(items))
    return out


def execute(fn, items, *, workers: int | None = None, ray_address: str | None = None, **kwargs):
    """:func:`run_parallel` on Ray, or :func:`local_parallel` in this process for ``workers == 0`` (and no
    address)."""
    if workers == 0 and ray_address is None:
        kwargs.pop("max_in_flight", None)
        return local_parallel(fn, items, **kwargs)
    return run_parallel(fn, items, workers=workers, ray_address=ray_address, **kwargs)


def execute_in_order(fn, items, **kwargs) -> list[Any]:
    """:func:`execute` of ``fn`` over ``items``, returning the results in the order of ``items`` (the tasks still
    run in parallel and finish in any order)."""
    items = list(items)
    done = {id(item): result for item, result in execute(fn, items, **kwargs)}
    return [done[id(item)] for item in items]
