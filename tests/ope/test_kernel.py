"""GK (kernelized IPW) on plain arrays: hand-computed values, q = 1, and the small-bandwidth limits."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import norm

from bsel.ope import InverseProbabilityWeighting, KernelizedIPW, SelfNormalizedInverseProbabilityWeighting


def test_hand_computed_value():
    r = np.array([-1.0, -2.0, -3.0])
    a = np.array([0.2, 0.45, 0.8])
    ae = np.array([[0.2, 0.2, 0.2], [0.5, 0.6, 0.9]])
    q = np.array([2.0, 1.0, 0.5])
    h = 0.3
    w = norm.pdf((ae - a) / h) / h / q
    est = KernelizedIPW(bandwidth=h)
    np.testing.assert_allclose(est.estimate_policy_value(r, a, ae, q), (w * r).mean(1))
    sn = KernelizedIPW(bandwidth=h, self_normalized=True)
    np.testing.assert_allclose(sn.estimate_policy_value(r, a, ae, q), (w * r).sum(1) / w.sum(1))
    thesis = KernelizedIPW(bandwidth=h, behaviour="thesis")
    w1 = norm.pdf((ae - a) / h) / h
    np.testing.assert_allclose(thesis.estimate_policy_value(r, a, ae), (w1 * r).mean(1))
    np.testing.assert_allclose(est.coverage(a, ae), [2 / 3, 1.0])
    assert KernelizedIPW().get_params()["bandwidth"] == 0.3


@pytest.mark.parametrize(
    ("kw", "density", "match"),
    [
        ({"bandwidth": 0.0}, np.ones(3), "bandwidth"),
        ({"bandwidth": -1}, np.ones(3), "bandwidth"),
        ({"behaviour": "kde"}, np.ones(3), "behaviour"),
        ({}, None, "needs behaviour_density"),
        ({}, np.array([1.0, 0.0, 1.0]), "> 0"),
    ],
)
def test_invalid(kw, density, match):
    est = KernelizedIPW(**kw)
    with pytest.raises(ValueError, match=match):
        est.estimate_policy_value(np.zeros(3), np.full(3, 0.5), np.full(3, 0.5), density)


def _grid_population(delta: float):
    """Every (state, grid action) pair, repeated in proportion to pi_b: the data *is* the behaviour population.

    Grid of spacing ``delta`` on [0.2, 0.8]; 3 states with different behaviour masses; smooth reward
    ``r(s, a) = -(a - c_s)^2 - 1``; the evaluation policy's deterministic action lies on the grid.
    """
    grid = np.round(np.arange(0.2, 0.8 + delta / 2, delta), 10)
    k = len(grid)
    rows_a, rows_s, rows_pb, rows_r = [], [], [], []
    centres = [0.35, 0.5, 0.6]
    for s, c in enumerate(centres):
        raw = 1.0 + 0.5 * np.sin(7 * grid + s)  # behaviour masses over the grid (not uniform)
        counts = np.round(raw / raw.min()).astype(int)
        pb = counts / counts.sum()
        for j in range(k):
            rows_a += [grid[j]] * counts[j]
            rows_s += [s] * counts[j]
            rows_pb += [pb[j]] * counts[j]
            rows_r += [-((grid[j] - c) ** 2) - 1.0] * counts[j]
    a, s, pb, r = map(np.asarray, (rows_a, rows_s, rows_pb, rows_r))
    a_e_state = np.array([0.4, 0.5, 0.55])  # on the grid for the spacings used
    return a, s, pb, r, a_e_state[s], grid


def test_self_normalised_gk_tends_to_discrete_snipw_as_h_shrinks():
    a, s, pb, r, ae, _ = _grid_population(0.05)
    q = pb / 0.05
    # discrete SNIPW of the deterministic policy: pi_e(a_t | s_t) = 1[a_t == a_e(s_t)]
    pe = (np.abs(a - ae) < 1e-9).astype(float)
    target = SelfNormalizedInverseProbabilityWeighting().estimate_policy_value(r, pe, pb)
    errs = [
        abs(KernelizedIPW(h, self_normalized=True).estimate_policy_value(r, a, ae, q) - target)
        for h in (0.1, 0.03, 0.01, 0.003)
    ]
    assert all(e2 < e1 for e1, e2 in zip(errs, errs[1:], strict=False))
    assert errs[-1] < 1e-12  # underflow-free log-space weights: exactly the discrete estimate
    # and the tiny-bandwidth estimate is finite, not 0/0
    assert np.isfinite(KernelizedIPW(1e-4, self_normalized=True).estimate_policy_value(r, a, ae, q))


def test_gk_tends_to_discrete_ipw_with_q_equal_mass_over_bin_width():
    delta = 0.002
    a, s, pb, r, ae, _ = _grid_population(delta)
    q = pb / delta  # discrete mass / bin width
    pe = (np.abs(a - ae) < 1e-9).astype(float)
    target = InverseProbabilityWeighting().estimate_policy_value(r, pe, pb)
    # the population value: each state's reward at its action, weighted by the state's share of rows
    share = np.bincount(s) / len(s)
    assert target == pytest.approx(share @ [-((0.4 - 0.35) ** 2) - 1, -1.0, -((0.55 - 0.6) ** 2) - 1], rel=1e-9)
    hs = (0.05, 0.02, 0.01, 0.005)
    errs = [KernelizedIPW(h).estimate_policy_value(r, a, ae, q) - target for h in hs]
    assert all(abs(e2) < abs(e1) for e1, e2 in zip(errs, errs[1:], strict=False))
    assert abs(errs[-1]) < 3e-5
    # the Gaussian kernel's smoothing bias h^2 / 2 * d2r/da2 = -h^2 for this quadratic reward
    np.testing.assert_allclose(errs[1:], [-(h**2) for h in hs[1:]], rtol=0.02)


def test_interval_and_diagnostics():
    rng = np.random.default_rng(0)
    a = rng.uniform(0.1, 1, 200)
    r = -((a - 0.4) ** 2) - rng.uniform(0, 0.1, 200)
    ae = np.clip(a[None, :] + rng.normal(0, 0.1, (4, 200)), 0.1, 1)
    est = KernelizedIPW(0.3)
    out = est.estimate_interval(r, a, ae, np.full(200, 1 / 0.9), n_bootstrap=200, random_state=1)
    assert np.all(out["low"] <= out["mean"]) and np.all(out["mean"] <= out["high"])
    d = est.diagnostics(est.log_weights(a, ae, np.full(200, 1 / 0.9)))
    assert np.all((d["ess"] > 0) & (d["ess"] <= 200))
