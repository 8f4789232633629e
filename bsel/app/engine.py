"""The app's calls into :mod:`bsel.selection`, cached per unit of work.

Rankings (``st.cache_data``) and selections (once per server process) are cached per zone, keyed by the library's
identity (folder + manifest version), the building, the logs' digests and the options as JSON; the loops over the
zones run in the page script so that the progress bar shows real progress, and a zone that is already cached
costs only its lookup.
Rankings are also kept on disk (:mod:`bsel.app.ranking_cache`), so a restarted server finds them again, and the
Overview fills them in the background (:func:`start_background_rankings`).
Nothing here is an algorithm: the work is :func:`bsel.selection.rank_all` (the function behind ``bsel rank``) and
:func:`bsel.workflows.select.select_from_logs` (the job of ``bsel select``).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import threading
from collections.abc import Callable, Sequence

import pandas as pd
import streamlit as st

from bsel.app.context import Inputs
from bsel.app.ranking_cache import RankingCache, background_fill, fill_status
from bsel.app.state import SelectionOptions
from bsel.ope import METHODS
from bsel.selection import SelectionConfig, rank_all
from bsel.selection.config import AUTO_METHOD
from bsel.workflows.select import select_from_logs

__all__ = [
    "compute_rankings",
    "compute_selection",
    "method_agreement",
    "methods",
    "rankings_status",
    "selection_config",
    "selection_status",
    "start_background_defaults",
    "start_background_rankings",
]

Progress = Callable[[int, int, str], None]


def methods() -> tuple[str, ...]:
    """The OPE methods in display order: the default methods of steps 3 and 5 first (for an ``"auto"`` step-5
    method, SNIP*, its choice on a building's own logs), then the others of :data:`bsel.ope.METHODS`."""
    defaults = SelectionOptions()
    step5_method = "snip" if defaults.step5_method == AUTO_METHOD else defaults.step5_method
    return tuple(dict.fromkeys((defaults.step3_method, step5_method, *METHODS)))


def step5_choices() -> tuple[str, ...]:
    """What the step-5 method can be: ``"auto"`` (chosen per zone from its logs) or one of :func:`methods`."""
    return (AUTO_METHOD, *methods())


def selection_config(options: SelectionOptions) -> SelectionConfig:
    """The :class:`bsel.selection.SelectionConfig` of the page's options."""
    return SelectionConfig(
        step3_method=options.step3_method,
        step5_method=options.step5_method,
        reward=options.reward,
        top_k=int(options.top_k),
        seed=int(options.seed),
        k_clusters=int(options.k_clusters) if options.k_clusters else None,
        n_representatives=int(options.n_representatives),
        n_states=int(options.n_states),
        anchor=float(options.anchor) if options.anchor else None,
    )


def _config_json(config) -> str:
    return json.dumps(config.to_dict(), sort_keys=True, default=str)


@st.cache_data(show_spinner=False, max_entries=500)
def _rank_unit(
    library_key: tuple,
    building: str,
    logs_key: tuple,
    zone: str,
    method_list: tuple[str, ...],
    config_json: str,
    disk_key: str,
    _library,
    _logs,
    _disk: RankingCache,
) -> pd.DataFrame:
    """All methods on one zone: :func:`bsel.selection.rank_all`, as ``bsel rank`` calls it (the methods share the
    estimators' work and rank exactly as one call per method); from the disk cache when it has the zone."""
    frame = _disk.get(disk_key)
    if frame is None:
        frame = _rank_zone(_library, _logs, method_list, config_json, zone)
        _disk.put(disk_key, frame)
    return frame


def _rank_zone(library, logs, method_list, config_json: str, zone: str) -> pd.DataFrame:
    return rank_all(library, logs, list(method_list), SelectionConfig.from_dict(json.loads(config_json)), zones=[zone])


def _disk_cache(inputs: Inputs) -> RankingCache:
    return RankingCache(inputs.settings.store_path.parent / "cache" / "rankings")


def _disk_keys(inputs: Inputs, zone_list: Sequence[str], method_list: Sequence[str], config_json: str) -> list[str]:
    digest = inputs.library.digest
    return [
        RankingCache.key(digest, inputs.building.ident, inputs.logs_choice.key, z, method_list, config_json)
        for z in zone_list
    ]


def rankings_status(inputs: Inputs, options: SelectionOptions) -> tuple[int, int, str]:
    """``(zones whose rankings are ready on disk, zones, state of the background fill)`` for every method
    (state as in :func:`bsel.app.ranking_cache.fill_status`)."""
    cj = _config_json(selection_config(options))
    return fill_status(_disk_cache(inputs), _disk_keys(inputs, _zones(inputs, None), methods(), cj))


def start_background_rankings(inputs: Inputs, options: SelectionOptions) -> None:
    """Fill the disk cache with every method's rankings of the zones still missing, in a background thread."""
    cj = _config_json(selection_config(options))
    zone_list = _zones(inputs, None)
    keys = _disk_keys(inputs, zone_list, methods(), cj)
    library, logs, method_list = inputs.library, inputs.logs, methods()
    work = [
        (key, functools.partial(_rank_zone, library, logs, method_list, cj, zone))
        for key, zone in zip(keys, zone_list, strict=True)
    ]
    background_fill(_disk_cache(inputs), work)


def _select_unit(library_key: tuple, building: str, logs_key: tuple, zone: str, config_json: str, _library, _logs):
    """One zone's selection, computed once per server process (shared with the background work)."""
    key = (library_key, building, logs_key, zone, config_json)
    return _SELECTIONS.get_or_compute(key, lambda: _select_zone(_library, _logs, config_json, zone, building))


def _select_zone(library, logs, config_json: str, zone: str, building: str):
    # the job of bsel select (bsel.workflows.select): a zone without meter-based credit rests on the model alone
    config = SelectionConfig.from_dict(json.loads(config_json))
    return select_from_logs(library, logs, config, zones=[zone], building=building)


class _OncePerKey:
    """A process-wide memo whose entries are computed once: a second caller of a key being computed waits for
    the first (the page script and the background thread never do the same work twice)."""

    def __init__(self) -> None:
        self._values: dict = {}
        self._locks: dict = {}
        self._guard = threading.Lock()

    def has(self, key) -> bool:
        return key in self._values

    def get_or_compute(self, key, compute):
        if key in self._values:
            return self._values[key]
        with self._guard:
            lock = self._locks.setdefault(key, threading.Lock())
        with lock:
            if key not in self._values:
                self._values[key] = compute()
        return self._values[key]


#: The per-zone selections of this server process, by (library, building, logs, zone, options).
_SELECTIONS = _OncePerKey()
_BACKGROUND: dict[tuple, threading.Thread] = {}
_BACKGROUND_LOCK = threading.Lock()


def _selection_keys(inputs: Inputs, options: SelectionOptions) -> list[tuple]:
    cj = _config_json(selection_config(options))
    ident, logs_key = inputs.building.ident, inputs.logs_choice.key
    return [(inputs.library_key, ident, logs_key, z, cj) for z in _zones(inputs, None)]


def _job(inputs: Inputs, keys: list[tuple]) -> tuple:
    return (inputs.library_key, inputs.building.ident, inputs.logs_choice.key, keys[0][-1] if keys else "")


def selection_status(inputs: Inputs, options: SelectionOptions) -> tuple[int, int, str]:
    """``(zones whose selection is ready in this process, zones, state of the background work)``; the state is
    ``"none"`` (not started), ``"running"`` or ``"ended"`` (finished; zones still missing failed there, and the
    page computes them itself to show why)."""
    keys = _selection_keys(inputs, options)
    thread = _BACKGROUND.get(_job(inputs, keys))
    state = "none" if thread is None else ("running" if thread.is_alive() else "ended")
    return sum(_SELECTIONS.has(k) for k in keys), len(keys), state


def start_background_defaults(inputs: Inputs, options: SelectionOptions) -> None:
    """In one background thread: the selection of every zone still missing, then every method's rankings of
    every zone (the Overview's heavy work), so that the page shows what is ready while it runs."""
    keys = _selection_keys(inputs, options)
    job = _job(inputs, keys)
    with _BACKGROUND_LOCK:
        if job in _BACKGROUND:  # started once per inputs and options: running, or ended
            return
        library, logs, building = inputs.library, inputs.logs, inputs.building.ident

        def run() -> None:
            for key in keys:
                try:
                    _SELECTIONS.get_or_compute(
                        key, functools.partial(_select_zone, library, logs, key[-1], key[3], building)
                    )
                except Exception:  # noqa: BLE001 - the page computes the zone itself and shows the error
                    continue
            start_background_rankings(inputs, options)

        thread = threading.Thread(target=run, name="bsel-defaults", daemon=True)
        _BACKGROUND[job] = thread
        thread.start()


def _zones(inputs: Inputs, zones: Sequence[str] | None) -> list[str]:
    logged = inputs.logs.zones
    return logged if zones is None else [z for z in zones if z in logged]


def compute_rankings(
    inputs: Inputs,
    options: SelectionOptions,
    method_list: Sequence[str] | None = None,
    zones: Sequence[str] | None = None,
    progress: Progress | None = None,
) -> pd.DataFrame:
    """Every policy scored and ranked by each method in each zone (the rows of :func:`bsel.selection.rank_all`).

    Columns of :func:`bsel.selection.rank_all` (``zone, policy_index, policy_id, score, rank``, the diagnostics
    ``rows_used, ess, coverage, ci_low, ci_high``, ``rows_excluded_hvac_off, method, reward`` and the manifest's
    ``source_zone, variant, diversity_weight``). ``progress(done, total, message)`` is called before each zone.
    """
    config = selection_config(options)
    cj = _config_json(config)
    method_list = list(method_list or methods())
    zone_list = _zones(inputs, zones)
    disk = _disk_cache(inputs)
    frames = []
    for i, (zone, key) in enumerate(zip(zone_list, _disk_keys(inputs, zone_list, method_list, cj), strict=True)):
        if progress is not None:
            progress(i, len(zone_list), zone)
        frames.append(
            _rank_unit(
                inputs.library_key,
                inputs.building.ident,
                inputs.logs_choice.key,
                zone,
                tuple(method_list),
                cj,
                key,
                inputs.library,
                inputs.logs,
                disk,
            )
        )
    if progress is not None:
        progress(len(zone_list), len(zone_list), "done")
    if not frames:
        return pd.DataFrame(columns=["zone", "policy_id", "method", "score", "rank"])
    return pd.concat(frames, ignore_index=True)


def compute_selection(
    inputs: Inputs, options: SelectionOptions, zones: Sequence[str] | None = None, progress: Progress | None = None
):
    """The two-step selection for each zone of the logs (a :class:`bsel.selection.Selection`)."""
    config = selection_config(options)
    cj = _config_json(config)
    zone_list = _zones(inputs, zones)
    if not zone_list:
        raise ValueError("the logs have no zone to select for")
    parts = []
    for i, zone in enumerate(zone_list):
        if progress is not None:
            progress(i, len(zone_list), zone)
        parts.append(
            _select_unit(
                inputs.library_key,
                inputs.building.ident,
                inputs.logs_choice.key,
                zone,
                cj,
                inputs.library,
                inputs.logs,
            )
        )
    if progress is not None:
        progress(len(zone_list), len(zone_list), "done")
    merged, model_only = {}, {}
    for part in parts:
        merged.update(part.zones)
        model_only.update(part.model_only_zones)
    first = parts[0]
    return dataclasses.replace(
        first,
        zones=merged,
        logs=first.logs,
        library=first.library,
        fingerprint=inputs.building.spec().fingerprint,
        model_only_zones=model_only,
    )


def method_agreement(rankings: pd.DataFrame, zone: str | None = None) -> pd.DataFrame:
    """Signed Spearman correlation between the methods' scores (one zone, or the mean over zones).

    Returns a square frame indexed and labelled by method.
    """
    from bsel.ope.metrics import spearman

    frame = rankings if zone is None else rankings[rankings["zone"] == zone]
    ms = list(dict.fromkeys(frame["method"]))
    per_zone: list[pd.DataFrame] = []
    for _, part in frame.groupby("zone", sort=True):
        wide = part.pivot_table(index="policy_id", columns="method", values="score")
        mat = pd.DataFrame(index=ms, columns=ms, dtype=float)
        for a in ms:
            for b in ms:
                if a in wide and b in wide:
                    both = wide[[a, b]].dropna()
                    mat.loc[a, b] = 1.0 if a == b else spearman(both[a].to_numpy(), both[b].to_numpy())
        per_zone.append(mat)
    if not per_zone:
        return pd.DataFrame(index=ms, columns=ms, dtype=float)
    stacked = pd.concat(per_zone, keys=range(len(per_zone)))
    return stacked.groupby(level=1, sort=False).mean().reindex(index=ms, columns=ms)  # NaN-skipping mean
