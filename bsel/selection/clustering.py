"""K-Means clustering of policy features, the elbow choice of k, and the representatives of each cluster.

Method.md 5.2-5.3 (thesis 4.3.1):

- K-Means (scikit-learn, ``n_init`` restarts, ``random_state=seed``) over the ``[P, m]`` feature matrix.
- k by the elbow of the inertia curve over ``k = k_min..k_max`` (bounded by ``P - 1`` and by the number of
  distinct feature vectors), found with :class:`kneed.KneeLocator` (``curve="convex", direction="decreasing"``).
  When kneed finds no knee (a straight or irregular curve), the fallback is the k whose normalised inertia lies
  furthest below the chord from the first to the last point of the curve (kneed's difference curve without
  its significance threshold); if the curve is flat, the smallest k tried. The choice is recorded in
  :attr:`ClusteringResult.k_source`. Kneedle normalises the curve to [0, 1], so on raw inertia the first large
  drops dominate and, for many tight clusters, it can stop one k early (6 blobs -> 5); ``elbow_on="log_inertia"``
  looks for the knee of ``log(inertia)`` instead, which weighs every drop by its ratio.
- Representatives: per cluster, the member nearest its **own** centroid (the published code summed the
  distances to all centroids) plus ``n - 1`` other members drawn without replacement with a seeded
  :class:`numpy.random.Generator`; all members if the cluster has ``n`` or fewer.

Clusters are numbered by their lowest member index (cluster 0 holds policy 0), so that labels do not depend on
K-Means' internal numbering.

K-Means and PCA run on one thread (``threadpoolctl``): the problems are small (P x m, m = 10), and OpenMP
threads competing with other work on the machine made a 480-policy clustering 30 times slower.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from kneed import KneeLocator
from sklearn.cluster import KMeans
from sklearn.decomposition import PCA
from threadpoolctl import threadpool_limits

__all__ = [
    "ELBOW_CURVES",
    "ClusteringResult",
    "cluster_policies",
    "elbow_k",
    "inertia_curve",
    "nearest_to_own_centroid",
    "pick_representatives",
]

#: Curves the elbow can be looked for on.
ELBOW_CURVES: tuple[str, ...] = ("inertia", "log_inertia")
#: Feature values are compared at this resolution when counting distinct feature vectors (actions in [0.1, 1]).
_DISTINCT_DECIMALS = 9


@dataclass(frozen=True, eq=False)
class ClusteringResult:
    """K-Means clustering of P policies for one target zone.

    Attributes
    ----------
    features : float64 ``[P, m]``, the clustered feature matrix (deterministic actions, fraction of air flow).
    k_range : int ``[K]``, the k of the inertia curve (empty when no curve could be computed).
    inertia : float64 ``[K]``, K-Means inertia (sum of squared distances to the own centroid) for each k.
    k : the number of clusters used.
    k_source : how k was chosen: ``"elbow"`` (kneed found a knee), ``"fallback"`` (no knee: furthest below the
        chord), ``"override"`` (given), ``"override_clamped"`` (given, but more than the distinct feature
        vectors; clamped to their number) or ``"single"`` (too few policies or distinct features for a curve:
        one cluster).
    labels : int ``[P]``, cluster of each policy, ``0..k-1``.
    centroids : float64 ``[k, m]``.
    projection : float64 ``[P, 2]``, the features projected on their first two principal components (for plots;
        zeros where the features have no variance in that direction).
    centroid_projection : float64 ``[k, 2]``, the centroids in the same projection.
    explained_variance_ratio : float64 ``[2]``, share of the feature variance along each projection axis.
    """

    features: np.ndarray
    k_range: np.ndarray
    inertia: np.ndarray
    k: int
    k_source: str
    labels: np.ndarray
    centroids: np.ndarray
    projection: np.ndarray
    centroid_projection: np.ndarray
    explained_variance_ratio: np.ndarray

    @property
    def sizes(self) -> np.ndarray:
        """int ``[k]``: members per cluster."""
        return np.bincount(self.labels, minlength=self.k)

    def members(self, cluster: int) -> np.ndarray:
        """Policy indices (ascending) of one cluster."""
        return np.flatnonzero(self.labels == cluster)

    def summary(self) -> dict:
        """JSON-serialisable summary (curve, k, its source, labels, projection variance)."""
        return {
            "k_range": [int(k) for k in self.k_range],
            "inertia": [float(v) for v in self.inertia],
            "k": int(self.k),
            "k_source": self.k_source,
            "labels": [int(v) for v in self.labels],
            "explained_variance_ratio": [float(v) for v in self.explained_variance_ratio],
        }


def _check_features(features) -> np.ndarray:
    x = np.asarray(features, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] == 0 or x.shape[1] == 0:
        raise ValueError(f"features must be a non-empty [P, m] array, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("features contain non-finite values")
    return x


def _n_distinct(x: np.ndarray) -> int:
    return int(np.unique(np.round(x, _DISTINCT_DECIMALS), axis=0).shape[0])


def _kmeans(x: np.ndarray, k: int, n_init: int, seed: int) -> KMeans:
    return KMeans(n_clusters=k, n_init=n_init, random_state=seed).fit(x)


def inertia_curve(features, k_range, *, n_init: int = 10, seed: int = 0) -> tuple[np.ndarray, list[KMeans]]:
    """K-Means inertia for each k of ``k_range``; returns ``(inertia [K], fitted models)``."""
    x = _check_features(features)
    with threadpool_limits(limits=1):
        models = [_kmeans(x, int(k), n_init, seed) for k in k_range]
    return np.array([m.inertia_ for m in models], dtype=np.float64), models


def elbow_k(k_range, inertia, *, curve: str = "inertia") -> tuple[int, str]:
    """The elbow of a decreasing inertia curve: ``(k, "elbow")`` from kneed, else ``(k, "fallback")``.

    Parameters
    ----------
    k_range : int ``[K]``, increasing, K >= 1.
    inertia : float ``[K]``, >= 0.
    curve : ``"inertia"`` (kneed on the inertia, the usual elbow) or ``"log_inertia"`` (on its logarithm;
        inertia is floored at 1e-12 of its largest value first).
    """
    ks = np.asarray(k_range, dtype=np.int64)
    y = np.asarray(inertia, dtype=np.float64)
    if ks.size == 0 or ks.shape != y.shape:
        raise ValueError(f"k_range and inertia must be non-empty and of equal length, got {ks.shape} and {y.shape}")
    if curve not in ELBOW_CURVES:
        raise ValueError(f"curve must be one of {', '.join(ELBOW_CURVES)}; got {curve!r}")
    if curve == "log_inertia":
        top = float(y.max())
        y = np.log(np.maximum(y, 1e-12 * top)) if top > 0 else np.zeros_like(y)
    if ks.size >= 3 and np.ptp(y) > 0:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # kneed warns "No knee/elbow found"; handled below
            knee = KneeLocator(ks, y, curve="convex", direction="decreasing").knee
        if knee is not None:
            return int(knee), "elbow"
    span = np.ptp(y)
    if ks.size < 3 or span == 0:
        return int(ks[0]), "fallback"
    xn = (ks - ks[0]) / (ks[-1] - ks[0])
    yn = (y - y.min()) / span
    below = yn[0] + (yn[-1] - yn[0]) * xn - yn  # how far the curve lies below its chord
    return int(ks[int(np.argmax(below))] if below.max() > 0 else ks[0]), "fallback"


def _relabel(labels: np.ndarray, centroids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Number clusters by their lowest member index."""
    order = []
    for lab in labels:
        if lab not in order:
            order.append(int(lab))
    order += [c for c in range(centroids.shape[0]) if c not in order]  # empty clusters (not expected) last
    new_of = np.empty(centroids.shape[0], dtype=np.int64)
    new_of[order] = np.arange(len(order))
    return new_of[labels], centroids[order]


def _project(x: np.ndarray, centroids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p = x.shape[0]
    proj = np.zeros((p, 2))
    cproj = np.zeros((centroids.shape[0], 2))
    ratio = np.zeros(2)
    n_comp = min(2, p, x.shape[1])
    if p < 2 or float(np.var(x, axis=0).sum()) == 0.0:
        return proj, cproj, ratio
    pca = PCA(n_components=n_comp, random_state=0).fit(x)
    proj[:, :n_comp] = pca.transform(x)
    cproj[:, :n_comp] = pca.transform(centroids)
    ratio[:n_comp] = np.nan_to_num(pca.explained_variance_ratio_)
    return proj, cproj, ratio


def cluster_policies(
    features,
    *,
    k: int | None = None,
    k_min: int = 2,
    k_max: int = 15,
    n_init: int = 10,
    seed: int = 0,
    elbow_on: str = "inertia",
) -> ClusteringResult:
    """Cluster P policies by their feature vectors with K-Means; k by the elbow unless given.

    Parameters
    ----------
    features : ``[P, m]`` deterministic actions (:func:`bsel.selection.features.policy_features`).
    k : number of clusters; ``None`` picks it by the elbow (see the module docstring). An override larger
        than the number of distinct feature vectors is clamped to it (``k_source="override_clamped"``).
    k_min, k_max : range of the elbow search, bounded above by ``P - 1`` and the distinct feature vectors.
    n_init : K-Means restarts.
    seed : ``random_state`` of K-Means.
    elbow_on : curve of the elbow search, ``"inertia"`` or ``"log_inertia"`` (:func:`elbow_k`).

    Returns
    -------
    ClusteringResult
        The inertia curve is computed in every case (it is what a plot of the elbow shows).
    """
    x = _check_features(features)
    if elbow_on not in ELBOW_CURVES:
        raise ValueError(f"elbow_on must be one of {', '.join(ELBOW_CURVES)}; got {elbow_on!r}")
    with threadpool_limits(limits=1):
        return _cluster(x, k, int(k_min), int(k_max), int(n_init), int(seed), elbow_on)


def _cluster(x: np.ndarray, k: int | None, k_min: int, k_max: int, n_init: int, seed: int, elbow_on: str):
    p = x.shape[0]
    if k is not None and not 1 <= int(k) <= p:
        raise ValueError(f"k must be between 1 and the number of policies ({p}); got {k}")
    distinct = _n_distinct(x)
    hi = min(k_max, p - 1, distinct)
    k_range = np.arange(k_min, hi + 1, dtype=np.int64) if hi >= k_min else np.zeros(0, dtype=np.int64)
    inertia, models = inertia_curve(x, k_range, n_init=n_init, seed=seed)

    if k is not None:
        chosen, source = (int(k), "override") if int(k) <= distinct else (distinct, "override_clamped")
    elif k_range.size:
        chosen, source = elbow_k(k_range, inertia, curve=elbow_on)
    else:
        chosen, source = 1, "single"  # too few policies or distinct features for a curve: one cluster

    model = models[int(np.flatnonzero(k_range == chosen)[0])] if chosen in k_range else _kmeans(x, chosen, n_init, seed)
    labels, centroids = _relabel(model.labels_.astype(np.int64), np.asarray(model.cluster_centers_, dtype=np.float64))
    proj, cproj, ratio = _project(x, centroids)
    return ClusteringResult(
        features=x,
        k_range=k_range,
        inertia=inertia,
        k=int(chosen),
        k_source=source,
        labels=labels,
        centroids=centroids,
        projection=proj,
        centroid_projection=cproj,
        explained_variance_ratio=ratio,
    )


def nearest_to_own_centroid(features, labels, centroids) -> np.ndarray:
    """For each cluster, the index of the member with the smallest Euclidean distance to **its own** centroid.

    Ties go to the lowest policy index. Returns int ``[k]`` (``-1`` for an empty cluster).
    """
    x = _check_features(features)
    labels = np.asarray(labels, dtype=np.int64)
    centroids = np.asarray(centroids, dtype=np.float64)
    out = np.full(centroids.shape[0], -1, dtype=np.int64)
    for c in range(centroids.shape[0]):
        idx = np.flatnonzero(labels == c)
        if idx.size:
            d = np.linalg.norm(x[idx] - centroids[c], axis=1)
            out[c] = idx[int(np.argmin(d))]
    return out


def pick_representatives(features, labels, centroids, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Representatives of each cluster: the member nearest its own centroid, then ``n - 1`` random members.

    Parameters
    ----------
    features, labels, centroids : as in :class:`ClusteringResult`.
    n : representatives per cluster (>= 1).
    rng : seeded generator; clusters are visited in order ``0..k-1``, so the same seed gives the same picks.

    Returns
    -------
    list of k int arrays: cluster ``c``'s representatives, the nearest-to-centroid member first, then the random
    draws in drawing order; all members (nearest first, then ascending) if the cluster has ``n`` or fewer.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1; got {n}")
    labels = np.asarray(labels, dtype=np.int64)
    nearest = nearest_to_own_centroid(features, labels, centroids)
    out = []
    for c, first in enumerate(nearest):
        if first < 0:
            out.append(np.zeros(0, dtype=np.int64))
            continue
        others = np.flatnonzero(labels == c)
        others = others[others != first]
        if others.size > n - 1:
            others = rng.choice(others, size=n - 1, replace=False)
        out.append(np.concatenate([[first], others]).astype(np.int64))
    return out
