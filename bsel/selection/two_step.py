"""Two-step policy selection per target zone (METHOD.md 5, thesis Figure 4.1); the record it makes,
:class:`~bsel.selection.records.Selection`, is in :mod:`bsel.selection.records`.

For each target zone, independently:

1. features: each library policy's deterministic actions at m states (:mod:`bsel.selection.features`);
2. K-Means clusters, k by the elbow (:mod:`bsel.selection.clustering`);
3. representatives of every cluster (nearest its own centroid + seeded random members), scored with the step-3 method
   [GK] on the zone's logs; clusters ranked by the mean score of their representatives
   (:mod:`bsel.selection.cluster_ranking`);
4. the top cluster is kept;
5. its members are scored with the step-5 method [SNIP*]; the selection is the top-1, and the top-k list is kept
   (:mod:`bsel.selection.member_ranking`).

This module only runs the steps in order and writes down what they found: the evidence of the pick
(:mod:`bsel.selection.evidence`), its warnings and diagnostics.

With an anchor (:attr:`SelectionConfig.anchor`, normally the best fixed fraction the target building's own
simulation found), steps 4-5 are replaced: every policy of the library is ranked by the mean distance of its
deterministic actions from the anchor over the zone's logged steps
(:func:`~bsel.selection.evidence.anchor_distances`), nearest first, and the kept cluster is the pick's.

Entry points: :func:`select` (all or some zones -> :class:`Selection`, written as ``bsel-selection/1`` JSON by
:meth:`Selection.to_json`) and :func:`select_zone` (one zone); ranking the whole library without clustering
(``bsel rank``) is :func:`bsel.selection.ranking.rank_all`. Every OPE call goes through a *scorer*
(:data:`bsel.selection.scoring.Scorer`, the signature of :func:`bsel.ope.score_policies`, the default), so tests
and studies can inject their own.

Seeding: one seed (:attr:`SelectionConfig.seed`) drives everything. The pooled-state sample, K-Means and the
estimators get it as given; the random representatives of a zone use ``numpy.random.default_rng([seed,
crc32(zone)])`` (:func:`~bsel.selection.cluster_ranking.zone_rng`), so a zone's selection does not depend on which
other zones are selected.
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from bsel.logs.loader import TIMESTAMP_FORMAT, LogTable
from bsel.ope import rank_order, score_policies
from bsel.policies.library import PolicyLibrary
from bsel.selection.cluster_ranking import score_clusters
from bsel.selection.clustering import cluster_policies
from bsel.selection.config import AUTO_METHOD, AUTO_RULE, SelectionConfig
from bsel.selection.evidence import ANCHOR_METHOD, anchor_evidence, pick_evidence
from bsel.selection.features import feature_states, initial_state, policy_features, pooled_feature_states
from bsel.selection.member_ranking import logged_action_notes, rank_by_anchor, rank_members
from bsel.selection.records import MAX_INFO_LIST, Selection, ZoneSelection, json_float, jsonable
from bsel.selection.scoring import Progress, Scorer, floor_diagnostic, zone_data, zone_list

__all__ = ["select", "select_zone"]

#: A selected policy whose estimate rests on fewer effective samples than this is flagged in the warnings.
LOW_ESS = 30.0


def select_zone(
    library: PolicyLibrary,
    logs: LogTable,
    zone: str,
    config: SelectionConfig,
    *,
    scorer: Scorer | None = None,
    pooled_states: np.ndarray | None = None,
    floors: Mapping[str, float | None] | None = None,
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
    floors : the building model's ventilation floors, zone -> constant minimum fraction or None where scheduled
        (:func:`bsel.validation.refine.model_floors`): steps 3 and 5 score the clipped policies
        ``max(action, floor)`` the building runs, and the diagnostics' ``floor`` says which floor (or why none:
        :func:`~bsel.selection.scoring.floor_diagnostic`). ``None``: unclipped, no ``floor`` entry.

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
    data = zone_data(logs, zone, config.include_hvac_off)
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
    action_floor, floor_diag = floor_diagnostic(floors, zone)
    step3 = score_clusters(scorer, bank, clus, data, zone, config, action_floor)
    rep_idx, rep_cluster, s3, cluster_scores = step3.indices, step3.clusters, step3.scored, step3.cluster_scores
    action_stats, warnings_ = logged_action_notes(data)
    if config.anchor is not None:
        # 4-5 with an anchor: every policy, nearest the anchor first; the kept cluster is the pick's
        members, distance, top_k = rank_by_anchor(bank, data, config)
        top, step5_method, s5, member_scores = int(clus.labels[members[0]]), ANCHOR_METHOD, None, -distance
    else:
        # 4: the top cluster; 5: its members, scored with the step-5 method (with "auto": chosen from the zone's logs)
        top = int(rank_order(cluster_scores)[0])
        members = clus.members(top)
        step5_method = config.step5_for(action_stats["logged_action_std"], action_stats["logged_action_distinct"])
        s5, top_k = rank_members(scorer, step5_method, bank, members, data, config, action_floor)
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
        **floor_diag,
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
    floors: Mapping[str, float | None] | None = None,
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
    floors : the building model's ventilation floors (:func:`select_zone`); ``None``: the policies unclipped.

    Returns
    -------
    Selection
        Same library, logs, config and zones give the same selection (up to ``created_utc``).
    """
    config = SelectionConfig() if config is None else config
    scorer = score_policies if scorer is None else scorer
    wanted = zone_list(logs, zones)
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
        out[zone] = select_zone(library, logs, zone, config, scorer=scorer, pooled_states=pooled, floors=floors)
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
