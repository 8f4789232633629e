"""Two-step policy selection per target zone (METHOD.md 5, thesis Figure 4.1); the record it makes,
:class:`~bsel.selection.records.Selection`, is in :mod:`bsel.selection.records`.

For each target zone, independently:

1. features: each library policy's deterministic actions at m states (:mod:`bsel.selection.features`);
2. K-Means clusters, k by the elbow (:mod:`bsel.selection.clustering`);
3. representatives of every cluster (nearest its own centroid + seeded random members), scored with the step-3 method
   [GK] on the zone's logs; clusters ranked by the mean score of their representatives;
4. the top cluster is kept;
5. its members are scored with the step-5 method [SNIP*]; the selection is the top-1, and the top-k list is kept.

With an anchor (:attr:`SelectionConfig.anchor`, normally the best fixed fraction the target building's own
simulation found), steps 4-5 are replaced: every policy of the library is ranked by the mean distance of its
deterministic actions from the anchor over the zone's logged steps (:func:`anchor_distances`), nearest first,
and the kept cluster is the pick's.

Entry points: :func:`select` (all or some zones -> :class:`Selection`, written as ``bsel-selection/1`` JSON by
:meth:`Selection.to_json`), :func:`select_zone` (one zone), :func:`rank_all` (one or several methods over the
whole library: ``bsel rank`` and the app's rankings). Every OPE call goes through a *scorer* with the signature of
:func:`bsel.ope.score_policies` (the default), so tests and studies can inject their own.

Seeding: one seed (:attr:`SelectionConfig.seed`) drives everything. The pooled-state sample, K-Means and the
estimators get it as given; the random representatives of a zone use ``numpy.random.default_rng([seed,
crc32(zone)])``, so a zone's selection does not depend on which other zones are selected.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from bsel.logs.errors import UnknownZoneError
from bsel.logs.loader import TIMESTAMP_FORMAT, LogTable, ZoneArrays, to_arrays
from bsel.ope import canonical_method, rank_order, ranks, score_methods, score_policies
from bsel.policies.bank import PolicyBank
from bsel.policies.library import PolicyLibrary
from bsel.selection.clustering import cluster_policies, pick_representatives
from bsel.selection.config import AUTO_METHOD, AUTO_RULE, SelectionConfig
from bsel.selection.evidence import ANCHOR_METHOD, anchor_distances, anchor_evidence, pick_evidence
from bsel.selection.features import feature_states, initial_state, policy_features, pooled_feature_states
from bsel.selection.records import (
    MAX_INFO_LIST,
    RankedPolicy,
    Selection,
    ZoneSelection,
    as_float,
    json_float,
    jsonable,
)

__all__ = [
    "Scorer",
    "rank_all",
    "rank_order",
    "select",
    "select_zone",
    "zone_rng",
]

#: ``scorer(method, bank, data, *, reward, random_state, n_bootstrap, **options) -> OPEResult`` (an object with
#: ``scores`` ``[P]``, higher is better, and ``diagnostics``, a DataFrame with one row per policy in bank order
#: and columns among ``rows_used, ess, coverage, ci_low, ci_high``; ``info``, a dict, is optional).
Scorer = Callable[..., Any]
#: ``progress(done, total, message)``: called before each zone (``done`` zones finished) and once at the end.
Progress = Callable[[int, int, str], None]
#: Per-policy diagnostics carried from the estimators into the ranked lists.
DIAGNOSTIC_COLUMNS: tuple[str, ...] = ("rows_used", "ess", "coverage", "ci_low", "ci_high")
#: Logged actions with fewer distinct values than this (or a spread below ``_CONSTANT_STD``) are flagged as
#: nearly deterministic (METHOD.md 3: the default controller holds one constant per zone).
_FEW_DISTINCT = 3
_CONSTANT_STD = 1e-3
#: A selected policy whose estimate rests on fewer effective samples than this is flagged in the warnings.
LOW_ESS = 30.0


# ------------------------------------------------------------------------------------------------------------
# Helpers
# ------------------------------------------------------------------------------------------------------------


def zone_rng(seed: int, zone: str) -> np.random.Generator:
    """The generator of a zone's random representatives: ``default_rng([seed, crc32(zone)])``."""
    return np.random.default_rng([int(seed), zlib.crc32(zone.encode("utf-8"))])


def _zone_list(logs: LogTable, zones: str | Iterable[str] | None) -> list[str]:
    known = logs.zones
    if zones is None:
        return known
    wanted = [zones] if isinstance(zones, str) else [str(z) for z in zones]
    for z in wanted:
        if z not in known:
            raise UnknownZoneError(z, known)
    return list(dict.fromkeys(wanted))


def _zone_data(logs: LogTable, zone: str, include_hvac_off: bool) -> ZoneArrays:
    data = to_arrays(logs, zone, include_hvac_off=include_hvac_off)
    if len(data) == 0:
        hint = "" if include_hvac_off else " (all its steps have the air loop off; include_hvac_off scores them)"
        raise ValueError(f"zone {zone!r} has no logged steps to score{hint}")
    return data


@dataclass(frozen=True, eq=False)
class _Scored:
    """Scores of a subset of the library: ``indices [n]`` into the library, ``scores [n]``, diagnostics."""

    indices: np.ndarray
    scores: np.ndarray
    diagnostics: pd.DataFrame
    info: dict
    result: Any


def _score(
    scorer: Scorer,
    method: str,
    bank: PolicyBank,
    indices: np.ndarray,
    data: ZoneArrays,
    config: SelectionConfig,
    options: Mapping[str, Any],
) -> _Scored:
    indices = np.asarray(indices, dtype=np.int64)
    sub = bank if indices.size == len(bank) and np.array_equal(indices, np.arange(len(bank))) else bank.subset(indices)
    result = scorer(
        method,
        sub,
        data,
        reward=config.reward,
        random_state=config.seed,
        n_bootstrap=config.n_bootstrap,
        **dict(options),
    )
    return _scored(result, indices, method)


def _scored(result: Any, indices: np.ndarray, method: str) -> _Scored:
    """The scores and diagnostics of an estimator's result on the policies ``indices`` of the library."""
    scores = np.asarray(result.scores, dtype=np.float64).reshape(-1)
    if scores.size != indices.size:
        raise ValueError(f"scorer returned {scores.size} scores for {indices.size} policies ({method})")
    raw = getattr(result, "diagnostics", None)
    diag = pd.DataFrame(index=range(indices.size))
    for col in DIAGNOSTIC_COLUMNS:
        if isinstance(raw, pd.DataFrame) and col in raw.columns and len(raw) == indices.size:
            diag[col] = pd.to_numeric(raw[col], errors="coerce").to_numpy(dtype=np.float64)
        else:
            diag[col] = np.nan
    info = getattr(result, "info", None)
    return _Scored(indices, scores, diag, dict(info) if isinstance(info, Mapping) else {}, result)


# ------------------------------------------------------------------------------------------------------------
# Records
# ------------------------------------------------------------------------------------------------------------


def _logged_action_notes(data: ZoneArrays) -> tuple[dict[str, Any], list[str]]:
    a = np.asarray(data.actions, dtype=np.float64)
    distinct = int(np.unique(np.round(a, 6)).size)
    std = float(a.std()) if a.size else math.nan
    notes = []
    if a.size and (distinct < _FEW_DISTINCT or std < _CONSTANT_STD):
        notes.append(
            f"the logged actions are nearly deterministic ({distinct} distinct value(s), std {std:.3g}): the "
            "estimates only see policies near those actions; read ESS and coverage"
        )
    return {"logged_action_distinct": distinct, "logged_action_std": std}, notes


def _rank_by_anchor(bank: PolicyBank, data: ZoneArrays, config: SelectionConfig):
    """Steps 4-5 with an anchor: ``(order [P], distance [P], top_k)``, every policy ranked by its mean distance
    from ``config.anchor`` on the zone's logged steps, nearest first."""
    distance = anchor_distances(bank, data.states, float(config.anchor))
    order = np.argsort(distance, kind="stable")
    top_k = [
        RankedPolicy(
            policy_id=bank.ids[int(j)],
            policy_index=int(j),
            score=float(-distance[j]),
            rank=rank,
            rows_used=float(len(data)),
        )
        for rank, j in enumerate(order[: config.top_k], start=1)
    ]
    return order, distance, top_k


def _rank_members(scorer, step5_method: str, bank: PolicyBank, members: np.ndarray, data: ZoneArrays, config):
    """Step 5: ``(scored, top_k)``, the top cluster's ``members`` scored with the step-5 method, best first."""
    s5 = _score(scorer, step5_method, bank, members, data, config, config.options_for(5, step5_method))
    top_k = []
    for rank, j in enumerate(rank_order(s5.scores)[: config.top_k], start=1):
        d = s5.diagnostics.iloc[int(j)]
        top_k.append(
            RankedPolicy(
                policy_id=bank.ids[int(members[j])],
                policy_index=int(members[j]),
                score=float(s5.scores[j]),
                rank=rank,
                ess=as_float(d["ess"]),
                coverage=as_float(d["coverage"]),
                ci_low=as_float(d["ci_low"]),
                ci_high=as_float(d["ci_high"]),
                rows_used=as_float(d["rows_used"]),
            )
        )
    return s5, top_k


def select_zone(
    library: PolicyLibrary,
    logs: LogTable,
    zone: str,
    config: SelectionConfig,
    *,
    scorer: Scorer | None = None,
    pooled_states: np.ndarray | None = None,
) -> ZoneSelection:
    """Two-step selection for one target zone.

    Parameters
    ----------
    library : the policy library (all its policies are candidates).
    logs : the target building's logs; only ``zone``'s rows are scored.
    zone : the target zone.
    config : the options.
    scorer : OPE scorer with the signature of :func:`bsel.ope.score_policies` (the default).
    pooled_states : the m-1 library states of the features, ``[m-1, 6]``; drawn with
        :func:`~bsel.selection.features.pooled_feature_states` when not given (:func:`select` draws them once).

    Returns
    -------
    ZoneSelection

    Raises
    ------
    UnknownZoneError
        If the logs have no rows of ``zone``.
    ValueError
        If no logged step of the zone is left to score.
    """
    scorer = score_policies if scorer is None else scorer
    data = _zone_data(logs, zone, config.include_hvac_off)
    if pooled_states is None:
        pooled_states = pooled_feature_states(library, config.n_states, config.seed)
    states = feature_states(pooled_states, initial_state(logs, zone))
    if states.shape[0] != config.n_states:
        raise ValueError(f"{states.shape[0]} feature states for n_states={config.n_states}")
    bank = library.bank
    ids = bank.ids

    # 1-2: features and clusters
    clus = cluster_policies(
        policy_features(bank, states),
        k=config.k_clusters,
        k_min=config.k_min,
        k_max=config.k_max,
        n_init=config.kmeans_n_init,
        seed=config.seed,
        elbow_on=config.elbow_on,
    )
    # 3: representatives, scored with the step-3 method; clusters ranked by the mean of their representatives
    rng = zone_rng(config.seed, zone)
    reps = pick_representatives(clus.features, clus.labels, clus.centroids, config.n_representatives, rng)
    rep_idx = np.concatenate(reps)
    rep_cluster = np.concatenate([np.full(r.size, c, dtype=np.int64) for c, r in enumerate(reps)])
    s3 = _score(scorer, config.step3_method, bank, rep_idx, data, config, config.options_for(3))
    cluster_scores = np.full(clus.k, math.nan)
    for c in range(clus.k):
        vals = s3.scores[rep_cluster == c]
        vals = vals[~np.isnan(vals)]
        if vals.size:
            cluster_scores[c] = float(vals.mean())
    action_stats, warnings_ = _logged_action_notes(data)
    if config.anchor is not None:
        # 4-5 with an anchor: every policy, nearest the anchor first; the kept cluster is the pick's
        members, distance, top_k = _rank_by_anchor(bank, data, config)
        top, step5_method, s5, member_scores = int(clus.labels[members[0]]), ANCHOR_METHOD, None, -distance
    else:
        # 4: the top cluster; 5: its members, scored with the step-5 method (with "auto": chosen from the zone's logs)
        top = int(rank_order(cluster_scores)[0])
        members = clus.members(top)
        step5_method = config.step5_for(action_stats["logged_action_std"], action_stats["logged_action_distinct"])
        s5, top_k = _rank_members(scorer, step5_method, bank, members, data, config)
        member_scores = s5.scores
    best = top_k[0]

    if math.isfinite(best.ess) and best.ess < LOW_ESS:
        warnings_.append(
            f"the selected policy's estimate rests on an effective sample size of {best.ess:.1f} "
            f"(of {len(data)} rows): treat its rank with caution"
        )
    if clus.k_source == "fallback":
        warnings_.append("no knee in the inertia curve: k taken furthest below its chord")
    if np.isnan(cluster_scores).all():
        warnings_.append(f"method {config.step3_method} gave no finite score to any representative")
    if np.isnan(member_scores).all():
        warnings_.append(f"method {step5_method} gave no finite score to any member of the top cluster")
    if config.anchor is None:
        evidence, reasons = pick_evidence(data, config, best, cluster_scores, member_scores, step5_method)
    else:
        evidence, reasons = anchor_evidence(config.anchor, -best.score)
    diagnostics = {
        "evidence": evidence,
        "evidence_reasons": reasons,
        "rows_used": len(data),
        "rows_excluded_hvac_off": int(data.n_excluded),
        "rows_logged": len(data) + int(data.n_excluded),
        "include_hvac_off": bool(config.include_hvac_off),
        "step3_method": config.step3_method,
        "step5_method": step5_method,
        **({"step5_rule": AUTO_RULE} if config.step5_method == AUTO_METHOD else {}),
        "reward": config.reward,
        "n_policies": len(bank),
        "k_source": clus.k_source,
        "n_scored_step3": int(rep_idx.size),
        "n_scored_step5": int(members.size),
        **({"anchor": config.anchor, "anchor_distance": -best.score} if config.anchor is not None else {}),
        "ess": json_float(best.ess),
        "coverage": json_float(best.coverage),
        **action_stats,
        "warnings": warnings_,
        "step3_info": jsonable(s3.info, MAX_INFO_LIST),
        "step5_info": jsonable(s5.info, MAX_INFO_LIST) if s5 is not None else {},
    }
    return ZoneSelection(
        zone=zone,
        policy_id=best.policy_id,
        policy_index=best.policy_index,
        cluster=top,
        n_clusters=clus.k,
        cluster_sizes=[int(v) for v in clus.sizes],
        representatives=[ids[int(i)] for i in rep_idx],
        representative_indices=[int(i) for i in rep_idx],
        representative_clusters=[int(c) for c in rep_cluster],
        representative_scores=[float(v) for v in s3.scores],
        cluster_scores=[float(v) for v in cluster_scores],
        top_k=top_k,
        diagnostics=diagnostics,
        clustering_summary=clus.summary(),
        feature_states=states.astype(np.float64).tolist(),
        clustering=clus,
        step3=s3.result,
        step5=s5.result if s5 is not None else None,
    )


def _logs_record(logs: LogTable) -> dict[str, Any]:
    empty = logs.frame.empty
    return {
        "source": logs.source,
        "start": None if empty else logs.start.strftime(TIMESTAMP_FORMAT),
        "end": None if empty else logs.end.strftime(TIMESTAMP_FORMAT),
        "rows": int(logs.n_rows),
    }


def select(
    library: PolicyLibrary,
    logs: LogTable,
    config: SelectionConfig | None = None,
    zones: str | Iterable[str] | None = None,
    progress: Progress | None = None,
    *,
    building: str = "",
    created_utc: str | None = None,
    code_version: str | None = None,
    scorer: Scorer | None = None,
    fingerprint: Mapping[str, Any] | None = None,
) -> Selection:
    """Select a policy for every (or each given) zone of the logs.

    Parameters
    ----------
    library : the policy library.
    logs : the target building's logs.
    config : options (defaults: the thesis's, :class:`SelectionConfig`).
    zones : zones to select for (a name or a list); ``None``: every zone of the logs. Each must be in the logs.
    progress : ``progress(done, total, message)``, called before each zone and once at the end.
    building : the building's name, recorded in the selection.
    created_utc : creation time to record (default: now, ``YYYY-MM-DDTHH:MM:SSZ``).
    code_version : code version to record (default: :func:`bsel.provenance.code_version`).
    scorer : OPE scorer (default :func:`bsel.ope.score_policies`).

    Returns
    -------
    Selection
        Same library, logs, config and zones give the same selection (up to ``created_utc``).
    """
    config = SelectionConfig() if config is None else config
    scorer = score_policies if scorer is None else scorer
    wanted = _zone_list(logs, zones)
    if created_utc is None:
        created_utc = dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    if code_version is None:
        from bsel.provenance import code_version as _code_version

        code_version = _code_version()
    pooled = pooled_feature_states(library, config.n_states, config.seed)
    out: dict[str, ZoneSelection] = {}
    for i, zone in enumerate(wanted):
        if progress is not None:
            progress(i, len(wanted), f"zone {zone}")
        out[zone] = select_zone(library, logs, zone, config, scorer=scorer, pooled_states=pooled)
    if progress is not None:
        progress(len(wanted), len(wanted), "done")
    return Selection(
        building=building,
        created_utc=created_utc,
        code_version=code_version,
        logs=_logs_record(logs),
        library={
            "name": library.name,
            "n_policies": len(library),
            "digest": library.digest,
            **({"sets": list(library.sets)} if library.sets else {}),
        },
        config=config,
        zones=out,
        fingerprint=dict(fingerprint or {}),
    )


def _score_methods(
    scorer: Scorer | None,
    methods: list[str],
    bank: PolicyBank,
    data: ZoneArrays,
    config: SelectionConfig,
    options: Mapping[str, Mapping[str, Any]],
) -> dict[str, _Scored]:
    """Every method of ``methods`` on the whole bank. With the default scorer, the methods that take the same
    options are scored together (:func:`bsel.ope.score_methods`: one behaviour model, actor and gradient pass and
    bootstrap for all of them), which gives exactly the scores of scoring each alone."""
    all_idx = np.arange(len(bank))
    if scorer is not None:
        return {m: _score(scorer, m, bank, all_idx, data, config, options[m]) for m in methods}
    groups: dict[str, list[str]] = {}
    for m in methods:
        groups.setdefault(json.dumps(dict(options[m]), sort_keys=True, default=str), []).append(m)
    out: dict[str, _Scored] = {}
    for group in groups.values():
        results = score_methods(
            group,
            bank,
            data,
            reward=config.reward,
            random_state=config.seed,
            n_bootstrap=config.n_bootstrap,
            **dict(options[group[0]]),
        )
        for m in group:
            out[m] = _scored(results[m], all_idx, m)
    return out


def rank_all(
    library: PolicyLibrary,
    logs: LogTable,
    method: str | Sequence[str],
    config: SelectionConfig | None = None,
    zones: str | Iterable[str] | None = None,
    *,
    options: Mapping[str, Any] | None = None,
    scorer: Scorer | None = None,
    progress: Progress | None = None,
) -> pd.DataFrame:
    """Score and rank every library policy in every (or each given) zone with one method or several (``bsel rank``,
    the app's Rankings page).

    Parameters
    ----------
    library, logs, zones, progress : as in :func:`select`.
    method : an OPE method name or alias (:func:`bsel.ope.canonical_method`; the ``method`` column holds the
        canonical name), or a sequence of them; several methods share the estimators' work on each zone and give
        the same rows as one call per method.
    config : reward, seed, bootstrap, HVAC-off filter and estimator options are taken from it.
    options : keyword options for the estimator(s); default: :meth:`SelectionConfig.method_options` of each method
        (``bandwidth`` for ``gk``, plus ``config.step3_options`` if it is the step-3 method and
        ``config.step5_options`` if it is the step-5 method).
    scorer : OPE scorer with the signature of :func:`bsel.ope.score_policies` (default: the estimators of
        :mod:`bsel.ope`).

    Returns
    -------
    DataFrame
        One row per (zone, method, policy), zones in order, then methods in the given order, and policies best
        first: ``zone, policy_index, policy_id, score, rank`` (1 = best, unique: NaN scores last, tied scores in
        library order, :func:`bsel.ope.rank_order`), ``rows_used, ess, coverage, ci_low, ci_high``,
        ``rows_excluded_hvac_off``, ``method, reward``, and the policy's ``source_zone, variant,
        diversity_weight`` from the manifest.
    """
    config = SelectionConfig() if config is None else config
    methods = list(dict.fromkeys(canonical_method(m) for m in ([method] if isinstance(method, str) else method)))
    if not methods:
        raise ValueError("no OPE method given")
    opts = {m: config.method_options(m) if options is None else dict(options) for m in methods}
    wanted = _zone_list(logs, zones)
    bank = library.bank
    all_idx = np.arange(len(bank))
    man = library.manifest
    frames = []
    for i, zone in enumerate(wanted):
        if progress is not None:
            progress(i, len(wanted), f"zone {zone}")
        data = _zone_data(logs, zone, config.include_hvac_off)
        scored = _score_methods(scorer, methods, bank, data, config, opts)
        for m in methods:
            s = scored[m]
            df = pd.DataFrame(
                {
                    "zone": zone,
                    "policy_index": all_idx,
                    "policy_id": bank.ids,
                    "score": s.scores,
                    "rank": ranks(s.scores),
                }
            )
            for col in DIAGNOSTIC_COLUMNS:
                df[col] = s.diagnostics[col].to_numpy()
            df["rows_excluded_hvac_off"] = int(data.n_excluded)
            df["method"] = m
            df["reward"] = config.reward
            for src, dst in (("zone", "source_zone"), ("variant", "variant"), ("diversity_weight", "diversity_weight")):
                df[dst] = man[src].to_numpy() if src in man.columns else None
            frames.append(df.sort_values("rank", kind="stable"))
    if progress is not None:
        progress(len(wanted), len(wanted), "done")
    columns = ["zone", "policy_index", "policy_id", "score", "rank", *DIAGNOSTIC_COLUMNS]
    columns += ["rows_excluded_hvac_off", "method", "reward", "source_zone", "variant", "diversity_weight"]
    if not frames:
        return pd.DataFrame(columns=columns)
    return pd.concat(frames, ignore_index=True)[columns]
