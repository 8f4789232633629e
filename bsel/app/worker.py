"""Entry point of a job's worker process: ``python -m bsel.app.worker <job folder>`` (see :mod:`bsel.app.jobs`).

Runs the job's task with a progress callback that rewrites ``progress.json`` (at most every 0.2 s, and always
for the last report), then writes the result or the error. SIGTERM is turned into a ``failed`` report.
"""

from __future__ import annotations

import importlib
import json
import signal
import sys
import time
import traceback
from pathlib import Path
from typing import Any

from bsel.app.jobs import write_json_atomic


class Progress:
    """The callback handed to a task: ``progress(done, total, message)``.

    Also accepts ``progress(fraction)`` (0-1), ``progress(message)`` or keyword arguments ``done``, ``total``,
    ``message``, so that tasks with either convention report through it.
    """

    def __init__(self, path: Path, min_interval: float = 0.2) -> None:
        self.path = path
        self.min_interval = min_interval
        self.state: dict[str, Any] = {"state": "running", "done": 0, "total": 0, "message": "started"}
        self._last = 0.0

    def __call__(self, *args: Any, **kwargs: Any) -> None:
        numbers = [a for a in args if isinstance(a, int | float) and not isinstance(a, bool)]
        texts = [a for a in args if isinstance(a, str)]
        if len(numbers) >= 2:
            self.state["done"], self.state["total"] = float(numbers[0]), float(numbers[1])
        elif len(numbers) == 1:
            self.state["done"], self.state["total"] = float(numbers[0]), 1.0
        for key in ("done", "total"):
            if key in kwargs and kwargs[key] is not None:
                self.state[key] = float(kwargs[key])
        message = kwargs.get("message") or (texts[0] if texts else None)
        if message:
            self.state["message"] = str(message)
        now = time.time()
        if now - self._last >= self.min_interval or self.state["done"] >= self.state["total"] > 0:
            self.flush()

    def flush(self, **extra: Any) -> None:
        self.state.update(extra)
        self.state["updated"] = time.time()
        write_json_atomic(self.path, self.state)
        self._last = self.state["updated"]


def _terminate(signum, frame):  # pragma: no cover - exercised through cancel_job
    raise SystemExit(f"stopped by signal {signum}")


def main(folder: str) -> int:
    folder_path = Path(folder)
    job = json.loads((folder_path / "job.json").read_text(encoding="utf-8"))
    progress = Progress(folder_path / "progress.json")
    signal.signal(signal.SIGTERM, _terminate)
    try:
        module_name, func_name = job["target"].split(":", 1)
        func = getattr(importlib.import_module(module_name), func_name)
        progress.flush(message="running")
        result = func(job.get("params") or {}, progress)
    except BaseException as exc:  # report everything, including SystemExit from SIGTERM
        traceback.print_exc()
        progress.flush(state="failed", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
        return 1
    progress.flush(state="done", message="finished", result=result)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv[1]))
