"""Cached loaders: the policy library and building models (``st.cache_resource``: shared, never mutated) and
the logs and store queries (``st.cache_data``: copied per caller, keyed by what they depend on).

Keys are plain values (paths, file digests, a fingerprint of the library's manifest) so that a cached result is
reused exactly when its inputs are the same: the same bytes uploaded twice are parsed once, and a library that
grows while training is reloaded.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import streamlit as st

from bsel.app.uploads import LogSource, load_log_sources
from bsel.app.validation_view import SHIPPED
from bsel.logs import LogTable
from bsel.policies import PolicyLibrary
from bsel.policies.library import LibraryError
from bsel.policies.sets import load_library_folders
from bsel.sim.model import BuildingModel, load_model
from bsel.store import ResultsStore

__all__ = [
    "cached_library",
    "cached_logs",
    "cached_model",
    "folders_fingerprint",
    "library_digests",
    "library_fingerprint",
    "load_library",
    "store_ground_truth_settings",
    "store_ground_truth",
    "validation_detail",
    "validation_groups",
    "validation_runs",
]


#: How long a page waits for the results store when another process (a validation, a sweep) holds it: long
#: enough for the store's short write transactions, short enough that a page never hangs (then an error is shown).
STORE_LOCK_TIMEOUT_S = 10.0


def _store(store_path: str) -> ResultsStore:
    return ResultsStore(store_path, lock_timeout=STORE_LOCK_TIMEOUT_S)


def library_fingerprint(directory: str | Path) -> tuple[int, int] | None:
    """``(mtime_ns, size)`` of the library's manifest, or None if there is none yet."""
    manifest = Path(directory) / "manifest.csv"
    try:
        stat = manifest.stat()
    except OSError:
        return None
    return (stat.st_mtime_ns, stat.st_size)


@st.cache_resource(show_spinner="Loading the policy library...", max_entries=2)
def cached_library(directory: str, fingerprint: tuple[int, int] | None) -> PolicyLibrary:
    """The library as of ``fingerprint`` (read once per version of the manifest, shared by all sessions)."""
    return PolicyLibrary.load(directory)


def folders_fingerprint(folders: tuple[tuple[str, str], ...]) -> tuple | None:
    """:func:`library_fingerprint` of every ``(name, folder)``; None if any folder has no library yet."""
    prints = tuple(library_fingerprint(folder) for _, folder in folders)
    return None if any(p is None for p in prints) else prints


@st.cache_resource(show_spinner="Combining the library sets...", max_entries=2)
def _cached_folders(folders: tuple[tuple[str, str], ...], fingerprint: tuple) -> PolicyLibrary:
    prints = {folder: fp for (_, folder), fp in zip(folders, fingerprint, strict=True)}
    return load_library_folders(folders, loader=lambda folder: cached_library(str(folder), prints[folder]))


def load_library(folders: tuple[tuple[str, str], ...]) -> PolicyLibrary:
    """The current library of ``(name, folder)`` pairs (:func:`bsel.app.state.library_folders`), several sets
    combined; a helpful :class:`LibraryError` if a folder has none yet (e.g. still training)."""
    for _, folder in folders:
        if library_fingerprint(folder) is None:
            raise LibraryError(
                f"no policy library in {folder} yet (no manifest.csv). Train one with `bsel library train`; "
                "policies appear as training runs finish."
            )
    return _cached_folders(tuple((str(n), str(f)) for n, f in folders), folders_fingerprint(folders))


@st.cache_resource(show_spinner="Reading the building model...", max_entries=8)
def cached_model(model_path: str) -> BuildingModel:
    """A building model with its VAV zones and air loops (the IDF is converted once per file)."""
    return load_model(model_path)


@st.cache_data(show_spinner="Reading the logs...", max_entries=8)
def cached_logs(sources: tuple[tuple[str, str, str], ...], zones: tuple[str, ...] | None) -> LogTable:
    """The session's logs, validated against the building's zones (``sources``: name, path, digest)."""
    return load_log_sources([LogSource(*s) for s in sources], zones)


def library_digests(library: PolicyLibrary) -> tuple[tuple[str, str], ...]:
    """``(policy_id, content digest)`` of every policy of a library: what the ground-truth loaders filter by (a
    plain, hashable cache key; the digests themselves are computed once per loaded library)."""
    return tuple(zip(library.ids, library.policy_digests, strict=True))


def _digest_map(digests: tuple[tuple[str, str], ...] | None) -> dict[str, str] | None:
    return None if digests is None else dict(digests)


@st.cache_data(ttl=10, show_spinner=False)
def store_ground_truth_settings(
    store_path: str, building: str, digests: tuple[tuple[str, str], ...] | None = None
) -> pd.DataFrame:
    """The ground-truth settings stored for a building (period, days, protocol, reward, sizes). With ``digests``
    (:func:`library_digests`) only values of those weights count, and settings without any are left out."""
    return _store(store_path).list_ground_truth(building, _digest_map(digests))


@st.cache_data(ttl=10, show_spinner=False)
def store_ground_truth(
    store_path: str,
    building: str,
    period_start: str,
    days: int,
    protocol: str,
    reward: str,
    digests: tuple[tuple[str, str], ...],
) -> pd.DataFrame:
    """The stored values of one setting for exactly the weights in ``digests`` (:func:`library_digests`):
    ``policy_id, zone, value, run_id, policy_digest``."""
    return _store(store_path).ground_truth(building, period_start, days, protocol, reward, dict(digests))


@st.cache_data(ttl=3, show_spinner=False)
def validation_groups(store_path: str, building: str | None = None) -> pd.DataFrame:
    """One row per validation (group of runs): ``group_id, created_at, status, controllers, n_runs`` (its default,
    selected and rotation runs), ``n_shipped`` (the stored run of the assignment the guard ships, 0 or 1),
    ``n_refinement`` (the refinement's stored runs), ``start, days, rotate, label``, newest first."""
    runs = _store(store_path).list_runs(kind="validation", building=building)
    if runs.empty:
        return pd.DataFrame(
            columns=[
                "group_id",
                "created_at",
                "building",
                "status",
                "controllers",
                "n_runs",
                "n_shipped",
                "n_refinement",
                "start",
                "days",
                "rotate",
                "label",
            ]
        )
    import json

    refinement = _store(store_path).list_runs(kind="refinement", building=building)
    n_refinement = refinement.groupby("group_id").size().to_dict() if len(refinement) else {}
    rows = []
    for gid, part in runs.groupby(runs["group_id"].fillna(runs["run_id"]), sort=False):
        cfg = json.loads(part["config_json"].iloc[-1] or "{}")
        statuses = set(part["status"])
        status = "failed" if "failed" in statuses else "running" if "running" in statuses else "done"
        rows.append(
            {
                "group_id": gid,
                "created_at": part["created_at"].min(),
                "building": part["building"].iloc[0],
                "status": status,
                "controllers": ", ".join(dict.fromkeys(part["controller"][::-1])),
                "n_runs": int((part["controller"] != SHIPPED).sum()),
                "n_shipped": int((part["controller"] == SHIPPED).sum()),
                "n_refinement": int(n_refinement.get(gid, 0)),
                "start": cfg.get("start"),
                "days": cfg.get("days"),
                "rotate": bool(cfg.get("rotate", False)),
                "label": part["label"].iloc[0],
            }
        )
    return pd.DataFrame(rows).sort_values("created_at", ascending=False).reset_index(drop=True)


@st.cache_data(ttl=3, show_spinner=False)
def validation_runs(store_path: str, group_id: str) -> pd.DataFrame:
    """Every stored run of one validation: its default, selected and rotation runs (kind ``validation``) and the
    refinement's (kind ``refinement``, controller ``candidate``), with ``config_json``."""
    store = _store(store_path)
    parts = [store.list_runs(kind=k, group_id=group_id) for k in ("validation", "refinement")]
    return pd.concat([p for p in parts if len(p)], ignore_index=True) if any(len(p) for p in parts) else parts[0]


@st.cache_data(ttl=3, show_spinner=False)
def validation_detail(store_path: str, group_id: str, extra_run_ids: tuple[str, ...] = ()) -> dict:
    """The runs of one validation with their KPIs, zone results and time series, each with a ``controller``
    column (``default``, ``selected``, ``rotation`` or ``guarded``: the assignment that ships) and ``run_id``.
    ``extra_run_ids``: refinement runs of the group whose zone results (and time series, where stored) are wanted
    too (``kpis`` holds only the validation runs)."""
    store = _store(store_path)
    runs = store.list_runs(kind="validation", group_id=group_id)
    done = runs[runs["status"] == "done"]
    kpis = store.kpis(done["run_id"].tolist()) if len(done) else pd.DataFrame()
    if extra_run_ids:
        extra = store.list_runs(kind="refinement", group_id=group_id)
        extra = extra[extra["run_id"].isin(extra_run_ids) & (extra["status"] == "done")]
        done = pd.concat([done, extra], ignore_index=True)
    zones, series = [], []
    for r in done.itertuples():
        z = store.zone_results(r.run_id)
        z["controller"], z["run_id"] = r.controller, r.run_id
        zones.append(z)
        t = store.timeseries(r.run_id)
        t["controller"], t["run_id"] = r.controller, r.run_id
        series.append(t)
    return {
        "runs": runs,
        "kpis": kpis,
        "zones": pd.concat(zones, ignore_index=True) if zones else pd.DataFrame(),
        "timeseries": pd.concat(series, ignore_index=True) if series else pd.DataFrame(),
    }
