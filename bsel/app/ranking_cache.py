"""Every method's ranking per zone, kept on disk and filled in the background.

Scoring the whole library with every method in every zone is the app's heaviest work (about 8 s for 480 policies
and 15 zones on two cores). The results are kept per zone on disk, keyed by the content of everything they
depend on (the library's weights digest, the building, the logs' digests, the zone, the methods, the selection
options and the code version), so a restarted server finds them again; and the Overview starts filling the
missing zones in a background thread as soon as it has shown the selection, while the page shows what is ready.
Each entry is a JSON file (pandas ``orient="table"``, which keeps the column types), written atomically.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

import pandas as pd

from bsel.provenance import code_version

__all__ = ["RankingCache", "background_fill", "fill_status"]

_LOCK = threading.Lock()
#: (cache folder, keys) -> the background thread that filled or fills them.
_THREADS: dict[tuple, threading.Thread] = {}


class RankingCache:
    """Rankings of one zone (the frame :func:`bsel.selection.rank_all` returns for it) by content key."""

    def __init__(self, folder: str | os.PathLike[str]):
        self.folder = Path(folder)

    @staticmethod
    def key(library_digest: str, building: str, logs_key, zone: str, methods: Sequence[str], config_json: str) -> str:
        """The entry's key: SHA-256 over everything the ranking depends on."""
        payload = json.dumps(
            [library_digest, building, [list(x) for x in logs_key], zone, list(methods), config_json, code_version()],
            sort_keys=True,
        )
        return hashlib.sha256(payload.encode()).hexdigest()[:24]

    def _path(self, key: str) -> Path:
        return self.folder / f"{key}.json"

    def get(self, key: str) -> pd.DataFrame | None:
        path = self._path(key)
        if not path.exists():
            return None
        try:
            return pd.read_json(path, orient="table")
        except ValueError:  # a damaged entry is computed again
            return None

    def put(self, key: str, frame: pd.DataFrame) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        tmp = self._path(key).with_suffix(f".{os.getpid()}.{threading.get_ident()}.tmp")
        frame.reset_index(drop=True).to_json(tmp, orient="table", index=False)
        os.replace(tmp, self._path(key))

    def has(self, key: str) -> bool:
        return self._path(key).exists()


def fill_status(cache: RankingCache, keys: Sequence[str]) -> tuple[int, int, str]:
    """``(zones ready, zones in all, state)`` with state ``"none"`` (no background fill of these keys was
    started in this process), ``"running"`` or ``"ended"`` (entries still missing failed there)."""
    ready = sum(cache.has(k) for k in keys)
    thread = _THREADS.get((str(cache.folder), tuple(keys)))
    state = "none" if thread is None else ("running" if thread.is_alive() else "ended")
    return ready, len(keys), state


def background_fill(cache: RankingCache, work: Sequence[tuple[str, Callable[[], pd.DataFrame]]]) -> None:
    """Compute, in one background thread, every ``(key, compute)`` whose entry is missing and store it; started
    once per set of keys in this process. An error in a zone leaves it missing (the page then computes it itself
    and shows the error there)."""
    job = (str(cache.folder), tuple(k for k, _ in work))
    missing = [(k, fn) for k, fn in work if not cache.has(k)]
    with _LOCK:
        if not missing or job in _THREADS:
            return

        def run() -> None:
            for key, compute in missing:
                if cache.has(key):
                    continue
                try:
                    cache.put(key, compute())
                except Exception:  # noqa: BLE001 - see the docstring
                    continue

        thread = threading.Thread(target=run, name="bsel-rankings", daemon=True)
        _THREADS[job] = thread
        thread.start()
