"""Long work outside the Streamlit script thread: one subprocess per job, progress in a small JSON file.

A job is a folder ``<jobs_root>/<job_id>/`` holding

``job.json``       what to run: the task name and its JSON parameters (written by :func:`start_job`);
``progress.json``  the worker's latest report: ``state`` (``running`` / ``done`` / ``failed``), ``done``,
                   ``total``, ``message``, ``result`` (the task's JSON result) or ``error``, timestamps; replaced
                   atomically at every update, so a reader never sees half a file;
``worker.log``     the worker's stdout and stderr.

The worker (:mod:`bsel.app.worker`) runs the task with a progress callback that rewrites ``progress.json``;
the page polls the file with :func:`read_job`. A job whose process died without writing ``done`` or
``failed`` is reported as failed. Results of simulations go to the results store, which the pages read.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bsel.app.settings import AppSettings

__all__ = ["TASKS", "JobStatus", "cancel_job", "list_jobs", "read_job", "start_job", "write_json_atomic"]

#: Task names a job may run -> ``module:function`` called as ``function(params, progress)``.
TASKS: dict[str, str] = {
    "validation": "bsel.app.tasks:run_validation",
    "finetune": "bsel.app.tasks:run_finetune",
}
#: Workers started by this process, so that finished ones are reaped (no zombies) when polled.
_CHILDREN: dict[str, subprocess.Popen] = {}


def write_json_atomic(path: Path, payload: Mapping[str, Any]) -> None:
    """Write JSON to a temporary file next to ``path`` and move it into place."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(payload, default=str), encoding="utf-8")
    os.replace(tmp, path)


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _alive(pid: int | None) -> bool:
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    with contextlib.suppress(OSError):  # a zombie (finished child not yet reaped) counts as dead
        stat = Path(f"/proc/{pid}/stat").read_text()
        if stat.rsplit(")", 1)[-1].split()[0] == "Z":
            return False
    return True


@dataclass
class JobStatus:
    """What a job's files say about it.

    Attributes
    ----------
    job_id, task : the job and the task it runs.
    state : ``running``, ``done`` or ``failed``.
    done, total : units of work finished and planned (``total`` 0 while unknown).
    message : the worker's latest description of what it is doing.
    result : the task's JSON result once ``done``.
    error : why it failed, once ``failed``.
    params : the task's parameters.
    created, updated : UNIX times.
    pid : the worker process.
    """

    job_id: str
    task: str
    state: str
    done: float = 0.0
    total: float = 0.0
    message: str = ""
    result: Any = None
    error: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    created: float = 0.0
    updated: float = 0.0
    pid: int | None = None

    @property
    def fraction(self) -> float:
        """Share of the work done, 0-1 (1 once done)."""
        if self.state == "done":
            return 1.0
        if self.total <= 0:
            return 0.0
        return max(0.0, min(1.0, self.done / self.total))

    @property
    def finished(self) -> bool:
        return self.state in ("done", "failed")


def start_job(
    jobs_root: str | Path, task: str, params: Mapping[str, Any], *, env: Mapping[str, str] | None = None
) -> str:
    """Start ``task`` with ``params`` in a new worker process; returns the job id at once.

    ``task`` is a name of :data:`TASKS` or, for tests, an explicit ``module:function``.
    """
    target = TASKS.get(task, task)
    if ":" not in target:
        raise ValueError(f"unknown task {task!r}; tasks: {', '.join(TASKS)}")
    job_id = f"{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:8]}"
    folder = Path(jobs_root) / job_id
    folder.mkdir(parents=True, exist_ok=False)
    now = time.time()
    write_json_atomic(
        folder / "job.json", {"job_id": job_id, "task": task, "target": target, "params": dict(params), "created": now}
    )
    write_json_atomic(
        folder / "progress.json", {"state": "running", "done": 0, "total": 0, "message": "starting", "updated": now}
    )
    log = open(folder / "worker.log", "ab")  # noqa: SIM115 - handed to the child, closed below
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "bsel.app.worker", str(folder)],
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            cwd=str(Path(__file__).resolve().parents[2]),
            env={**os.environ, **AppSettings.from_env().job_env(), **(env or {})},
            start_new_session=True,  # survives the script rerun and the browser tab; not killed with Streamlit's group
        )
    finally:
        log.close()
    (folder / "pid").write_text(str(proc.pid))
    _CHILDREN[job_id] = proc
    return job_id


def read_job(jobs_root: str | Path, job_id: str) -> JobStatus:
    """The current status of a job (a dead worker that left ``running`` is reported ``failed``)."""
    folder = Path(jobs_root) / job_id
    proc = _CHILDREN.get(job_id)
    if proc is not None and proc.poll() is not None:
        _CHILDREN.pop(job_id, None)
    job = _read_json(folder / "job.json")
    if job is None:
        raise FileNotFoundError(f"no job {job_id!r} in {jobs_root}")
    prog = _read_json(folder / "progress.json") or {"state": "running", "message": "starting"}
    try:
        pid = int((folder / "pid").read_text())
    except (OSError, ValueError):
        pid = None
    status = JobStatus(
        job_id=job_id,
        task=str(job.get("task")),
        state=str(prog.get("state", "running")),
        done=float(prog.get("done") or 0),
        total=float(prog.get("total") or 0),
        message=str(prog.get("message") or ""),
        result=prog.get("result"),
        error=prog.get("error"),
        params=job.get("params") or {},
        created=float(job.get("created") or 0),
        updated=float(prog.get("updated") or 0),
        pid=pid,
    )
    if status.state == "running" and pid is not None and not _alive(pid):
        time.sleep(0.2)  # the worker may have written its last report just now
        prog = _read_json(folder / "progress.json") or {}
        if prog.get("state") in ("done", "failed"):
            return read_job(jobs_root, job_id)
        status.state = "failed"
        status.error = "the worker process ended without a result; see worker.log in " + str(folder)
    return status


def list_jobs(jobs_root: str | Path, task: str | None = None) -> list[JobStatus]:
    """Every job under ``jobs_root`` (optionally of one task), newest first."""
    root = Path(jobs_root)
    if not root.is_dir():
        return []
    out = []
    for folder in sorted(root.iterdir(), reverse=True):
        if not (folder / "job.json").exists():
            continue
        with contextlib.suppress(FileNotFoundError):
            status = read_job(root, folder.name)
            if task is None or status.task == task:
                out.append(status)
    return out


def cancel_job(jobs_root: str | Path, job_id: str) -> bool:
    """Stop a running job's worker (SIGTERM to the process group it leads); True if one was signalled."""
    status = read_job(jobs_root, job_id)
    if status.finished or status.pid is None or not _alive(status.pid):
        return False
    try:
        os.killpg(status.pid, signal.SIGTERM)  # the worker leads its own session (start_new_session)
    except ProcessLookupError:
        return False
    return True
