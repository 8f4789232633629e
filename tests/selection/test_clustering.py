"""Clustering: elbow recovers a known k, overrides and fallbacks, nearest-own-centroid representatives."""

from __future__ import annotations

import numpy as np
import pytest

from bsel.selection import (
    cluster_policies,
    elbow_k,
    nearest_to_own_centroid,
    pick_representatives,
    zone_rng,
)


def _blobs(k: int, per: int = 15, m: int = 10, seed: int = 0, noise: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    centers = rng.uniform(0.1, 1.0, size=(k, m))
    truth = np.repeat(np.arange(k), per)
    x = centers[truth] + rng.normal(scale=noise, size=(k * per, m))
    perm = rng.permutation(k * per)
    return x[perm], truth[perm]


@pytest.mark.parametrize(
    ("k_true", "elbow_on"),
    [(3, "inertia"), (4, "inertia"), (3, "log_inertia"), (6, "log_inertia")],
)
def test_elbow_recovers_true_k_on_separated_blobs(k_true, elbow_on):
    x, truth = _blobs(k_true, seed=k_true)
    res = cluster_policies(x, seed=0, elbow_on=elbow_on)
    assert res.k_source == "elbow"
    assert res.k == k_true
    assert list(res.k_range) == list(range(2, 16))
    assert res.inertia.shape == (14,) and np.all(np.diff(res.inertia[: k_true - 1]) < 0)
    # the clusters are the true blobs (up to numbering)
    for c in range(k_true):
        assert np.unique(truth[res.labels == c]).size == 1
    assert res.centroids.shape == (k_true, 10)
    assert res.projection.shape == (x.shape[0], 2) and res.centroid_projection.shape == (k_true, 2)
    assert res.explained_variance_ratio.sum() <= 1.0 + 1e-9
    assert res.sizes.sum() == x.shape[0]


def test_clusters_are_numbered_by_lowest_member_and_seeded():
    x, _ = _blobs(4, seed=1)
    a, b = cluster_policies(x, seed=3), cluster_policies(x, seed=3)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.centroids, b.centroids)
    firsts = [int(np.flatnonzero(a.labels == c)[0]) for c in range(a.k)]
    assert firsts == sorted(firsts) and a.labels[0] == 0
    # centroids follow the renumbering
    for c in range(a.k):
        np.testing.assert_allclose(a.centroids[c], x[a.labels == c].mean(0), atol=1e-12)


def test_k_override_clamped_and_single():
    x, _ = _blobs(4, seed=2)
    res = cluster_policies(x, k=2)
    assert (res.k, res.k_source) == (2, "override") and set(res.labels) == {0, 1}
    assert res.k_range.size == 14  # the curve is still there for plots
    three = np.repeat(np.eye(3), 4, axis=0)  # 12 policies, 3 distinct feature vectors
    res = cluster_policies(three, k=5)
    assert (res.k, res.k_source) == (3, "override_clamped")
    res = cluster_policies(three)
    assert list(res.k_range) == [2, 3]
    res = cluster_policies(np.array([[0.2, 0.3], [0.8, 0.9]]))
    assert (res.k, res.k_source) == (1, "single")
    res = cluster_policies(np.array([[0.2, 0.3]]))
    assert (res.k, res.k_source) == (1, "single") and res.projection.shape == (1, 2)


def test_elbow_fallback_when_no_knee():
    ks = np.arange(2, 16)
    assert elbow_k(ks, 100.0 - 5.0 * ks) == (2, "fallback")  # straight line: no elbow, smallest k
    assert elbow_k(ks, np.full(ks.size, 3.0)) == (2, "fallback")  # flat
    assert elbow_k([2, 3], [10.0, 1.0]) == (2, "fallback")  # too short for kneed
    k, source = elbow_k(ks, 1.0 / (ks - 1.0))
    assert source == "elbow" and 2 < k < 8


@pytest.mark.parametrize(
    ("features", "k", "message"),
    [
        (np.zeros((0, 3)), None, "non-empty"),
        (np.array([[np.nan, 1.0]]), None, "non-finite"),
        (np.zeros((4, 2)), 5, "between 1 and the number of policies"),
        (np.zeros(4), None, r"\[P, m\]"),
    ],
)
def test_cluster_policies_rejects_bad_input(features, k, message):
    with pytest.raises(ValueError, match=message):
        cluster_policies(features, k=k)


def test_nearest_member_is_measured_to_its_own_centroid():
    # cluster 0 around (0, 0), cluster 1 at (10, 0). The member nearest its own centroid is c = (-0.2, 0); the
    # published code's "distance summed over all centroids" would pick b = (0.6, 0), the one nearest cluster 1.
    x = np.array([[-0.4, 0.0], [0.6, 0.0], [-0.2, 0.0], [10.0, 1.0], [10.0, -1.0], [9.5, 0.0], [10.5, 0.0]])
    labels = np.array([0, 0, 0, 1, 1, 1, 1])
    centroids = np.array([[0.0, 0.0], [10.0, 0.0]])
    assert list(nearest_to_own_centroid(x, labels, centroids)) == [2, 5]
    summed = np.linalg.norm(x[:3, None, :] - centroids[None], axis=2).sum(1)
    assert int(np.argmin(summed)) == 1  # what the defect would have chosen
    reps = pick_representatives(x, labels, centroids, 5, np.random.default_rng(0))
    assert list(reps[0]) == [2, 0, 1]  # fewer members than n: all, nearest first
    assert reps[1][0] == 5 and sorted(reps[1]) == [3, 4, 5, 6]


def test_random_representatives_are_seeded():
    x, _ = _blobs(3, per=20, seed=4)
    res = cluster_policies(x, k=3)
    a = pick_representatives(x, res.labels, res.centroids, 5, zone_rng(0, "Core_mid"))
    b = pick_representatives(x, res.labels, res.centroids, 5, zone_rng(0, "Core_mid"))
    nearest = nearest_to_own_centroid(x, res.labels, res.centroids)
    for c in range(3):
        np.testing.assert_array_equal(a[c], b[c])
        assert a[c].size == 5 and np.unique(a[c]).size == 5
        assert a[c][0] == nearest[c] and np.all(res.labels[a[c]] == c)
    others = [pick_representatives(x, res.labels, res.centroids, 5, zone_rng(s, "Core_mid")) for s in range(1, 6)]
    assert any(not np.array_equal(o[c], a[c]) for o in others for c in range(3))
    with pytest.raises(ValueError, match="n must be >= 1"):
        pick_representatives(x, res.labels, res.centroids, 0, zone_rng(0, "z"))
