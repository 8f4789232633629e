"""Step 3 of the two-step selection (METHOD.md 5.3): the representatives of every cluster, scored with the
step-3 method [GK] on the zone's logs, and the clusters ranked by the mean score of their representatives.

The random representatives of a zone use :func:`zone_rng`, ``numpy.random.default_rng([seed, crc32(zone)])``, so
a zone's selection does not depend on which other zones are selected.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import numpy as np

from bsel.logs.loader import ZoneArrays
from bsel.policies.bank import PolicyBank
from bsel.selection.clustering import ClusteringResult, pick_representatives
from bsel.selection.config import SelectionConfig
from bsel.selection.scoring import Scored, Scorer, score_subset

__all__ = ["ClusterScores", "score_clusters", "zone_rng"]


def zone_rng(seed: int, zone: str) -> np.random.Generator:
    """The generator of a zone's random representatives: ``default_rng([seed, crc32(zone)])``."""
    return np.random.default_rng([int(seed), zlib.crc32(zone.encode("utf-8"))])


@dataclass(frozen=True, eq=False)
class ClusterScores:
    """Step 3 on one zone: the representatives ``indices [R]`` into the library (cluster by cluster), the cluster
    of each (``clusters [R]``), their step-3 scores (``scored``, in the same order) and each cluster's mean score
    (``cluster_scores [k]``, NaN where no representative has a finite score)."""

    indices: np.ndarray
    clusters: np.ndarray
    scored: Scored
    cluster_scores: np.ndarray


def score_clusters(
    scorer: Scorer,
    bank: PolicyBank,
    clustering: ClusteringResult,
    data: ZoneArrays,
    zone: str,
    config: SelectionConfig,
    action_floor: float | None = None,
) -> ClusterScores:
    """Step 3: ``config.n_representatives`` representatives of every cluster of ``clustering`` (drawn with
    :func:`zone_rng` of ``config.seed`` and ``zone``), scored with ``config.step3_method`` on ``data``; the
    clusters' scores are the means of their representatives' finite scores. ``action_floor``: the zone's
    ventilation floor, the clipped policies are scored (:func:`~bsel.selection.scoring.score_subset`)."""
    reps = pick_representatives(
        clustering.features,
        clustering.labels,
        clustering.centroids,
        config.n_representatives,
        zone_rng(config.seed, zone),
    )
    rep_idx = np.concatenate(reps)
    rep_cluster = np.concatenate([np.full(r.size, c, dtype=np.int64) for c, r in enumerate(reps)])
    s3 = score_subset(scorer, config.step3_method, bank, rep_idx, data, config, config.options_for(3), action_floor)
    cluster_scores = np.full(clustering.k, math.nan)
    for c in range(clustering.k):
        vals = s3.scores[rep_cluster == c]
        vals = vals[~np.isnan(vals)]
        if vals.size:
            cluster_scores[c] = float(vals.mean())
    return ClusterScores(rep_idx, rep_cluster, s3, cluster_scores)
