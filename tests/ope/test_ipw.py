"""IPW / SNIPW on plain arrays: hand-computed values, invariances, bin masses, bootstrap."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import norm

from bsel.ope import InverseProbabilityWeighting, SelfNormalizedInverseProbabilityWeighting, bin_log_mass
from bsel.ope.base import bootstrap_counts, effective_sample_size

R = np.array([-1.0, -2.0, 0.0, -4.0])
PB = np.array([0.5, 0.25, 0.5, 0.8])
PE = np.array([[0.5, 0.5, 0.25, 0.4], [0.0, 0.25, 1.0, 0.8]])


def test_hand_computed_values():
    # w = [1, 2, 0.5, 0.5] and [0, 1, 2, 1]
    ipw = InverseProbabilityWeighting().estimate_policy_value(R, PE, PB)
    np.testing.assert_allclose(ipw, [(-1 - 4 + 0 - 2) / 4, (0 - 2 + 0 - 4) / 4])
    sn = SelfNormalizedInverseProbabilityWeighting().estimate_policy_value(R, PE, PB)
    np.testing.assert_allclose(sn, [(-1 - 4 + 0 - 2) / 4.0, (-2 - 4) / 4.0])
    assert isinstance(InverseProbabilityWeighting().estimate_policy_value(R, PE[0], PB), float)
    np.testing.assert_allclose(
        InverseProbabilityWeighting().importance_weights(PE, PB), [[1, 2, 0.5, 0.5], [0, 1, 2, 1]]
    )


def test_snipw_unchanged_when_all_weights_are_scaled():
    rng = np.random.default_rng(0)
    r = -rng.uniform(0, 1, 50)
    lw = rng.normal(0, 2, (3, 50))
    est = SelfNormalizedInverseProbabilityWeighting()
    base = est.estimate_policy_value_from_log_weights(r, lw)
    for c in (1e-30, 0.1, 7.0, 1e30):
        np.testing.assert_allclose(est.estimate_policy_value_from_log_weights(r, lw + np.log(c)), base, rtol=1e-12)
    # IPW scales with the weights
    ipw = InverseProbabilityWeighting()
    np.testing.assert_allclose(
        ipw.estimate_policy_value_from_log_weights(r, lw + np.log(3.0)),
        3.0 * ipw.estimate_policy_value_from_log_weights(r, lw),
    )


def test_policy_equal_to_behaviour_gets_ratios_of_one():
    rng = np.random.default_rng(1)
    pb = rng.uniform(0.05, 1.0, 40)
    r = -rng.uniform(0, 1, 40)
    w = InverseProbabilityWeighting().importance_weights(pb, pb)
    np.testing.assert_array_equal(w, np.ones(40))
    assert InverseProbabilityWeighting().estimate_policy_value(r, pb, pb) == pytest.approx(r.mean())
    assert SelfNormalizedInverseProbabilityWeighting().estimate_policy_value(r, pb, pb) == pytest.approx(r.mean())
    ess, share = effective_sample_size(np.zeros((1, 40)))
    assert ess[0] == pytest.approx(40) and share[0] == pytest.approx(1 / 40)


def test_no_support_is_finite_and_documented_value():
    lw = np.full((1, 4), -np.inf)
    assert SelfNormalizedInverseProbabilityWeighting().estimate_policy_value_from_log_weights(R, lw)[0] == -4.0
    est = SelfNormalizedInverseProbabilityWeighting(no_support="mean")
    assert est.estimate_policy_value_from_log_weights(R, lw)[0] == pytest.approx(R.mean())
    assert InverseProbabilityWeighting().estimate_policy_value_from_log_weights(R, lw)[0] == 0.0
    # weights that all underflow in linear space still give the weighted mean
    tiny = np.log(np.array([[1.0, 3.0, 0.0, 0.0]]) + 1e-300) - 2000.0
    assert SelfNormalizedInverseProbabilityWeighting().estimate_policy_value_from_log_weights(R, tiny)[0] == (
        pytest.approx((-1 - 6) / 4)
    )
    assert effective_sample_size(lw)[0][0] == 0.0


@pytest.mark.parametrize(
    ("pe", "pb", "match"),
    [
        (PE, np.array([0.5, 0.0, 0.5, 0.8]), "behaviour probabilities must be > 0"),
        (-PE, PB, "must be >= 0"),
        (PE[:, :3], PB, r"\[N\] or \[P, N\]"),
        (np.full((2, 4), np.nan), PB, "non-finite"),
    ],
)
def test_invalid_inputs(pe, pb, match):
    with pytest.raises(ValueError, match=match):
        InverseProbabilityWeighting().estimate_policy_value(R, pe, pb)


def test_no_support_validated_at_estimate_time():
    est = SelfNormalizedInverseProbabilityWeighting(no_support="worst")  # stored unchanged
    assert est.get_params() == {"no_support": "worst"}
    with pytest.raises(ValueError, match="no_support"):
        est.estimate_policy_value(R, PE, PB)


def test_bin_log_mass_matches_scipy_and_is_stable_in_the_tails():
    rng = np.random.default_rng(2)
    mu = rng.normal(0, 2, (3, 200))
    sigma = np.array([0.5, 1.0, 2.0])
    lo = rng.normal(0, 2, 200)
    hi = lo + rng.uniform(0.01, 2, 200)
    lo[:5], hi[-5:] = -np.inf, np.inf
    za, zb = (lo - mu) / sigma[:, None], (hi - mu) / sigma[:, None]
    # reference without cancellation: upper-tail bins from survival functions
    expect = np.where(za > 0, norm.sf(za) - norm.sf(zb), norm.cdf(zb) - norm.cdf(za))
    np.testing.assert_allclose(np.exp(bin_log_mass(mu, sigma, lo, hi)), expect, rtol=1e-8, atol=1e-300)
    # Far tails: both edges 40 sd above or below the mean: finite logs, correct to first order.
    lm = bin_log_mass(np.zeros((1, 2)), np.ones(1), np.array([40.0, -41.0]), np.array([41.0, -40.0]))
    assert np.all(np.isfinite(lm))
    np.testing.assert_allclose(lm[0], norm.logsf(40.0), rtol=1e-3)
    # zero-width bins (e.g. entirely below the action range) have mass 0: log -inf, not NaN
    z = bin_log_mass(np.zeros((1, 2)), np.ones(1), np.array([-np.inf, 1.0]), np.array([-np.inf, 1.0]))
    assert np.all(z == -np.inf)
    # the masses of a partition sum to 1
    edges = np.r_[-np.inf, np.linspace(-3, 3, 9), np.inf]
    m = np.exp(bin_log_mass(np.full((1, 10), 0.7), np.array([1.3]), edges[:-1], edges[1:]))
    assert m.sum() == pytest.approx(1.0)


def test_bootstrap_interval_contains_estimate_and_is_seeded():
    rng = np.random.default_rng(3)
    n = 300
    r = -rng.gamma(2.0, 0.1, n)
    pb = rng.uniform(0.2, 1.0, n)
    pe = np.clip(pb[None, :] * rng.uniform(0.5, 1.5, (5, n)), 0, 1)
    for est in (InverseProbabilityWeighting(), SelfNormalizedInverseProbabilityWeighting()):
        a = est.estimate_interval(r, pe, pb, n_bootstrap=300, random_state=7)
        b = est.estimate_interval(r, pe, pb, n_bootstrap=300, random_state=7)
        c = est.estimate_interval(r, pe, pb, n_bootstrap=300, random_state=8)
        assert np.all(a["low"] <= a["mean"]) and np.all(a["mean"] <= a["high"])
        assert np.all(a["low"] < a["high"])
        np.testing.assert_array_equal(a["low"], b["low"])
        np.testing.assert_array_equal(a["high"], b["high"])
        assert not np.array_equal(a["low"], c["low"])


def test_bootstrap_counts():
    c = bootstrap_counts(50, 20, 0)
    assert c.shape == (20, 50) and np.all(c.sum(1) == 50)
    np.testing.assert_array_equal(c, bootstrap_counts(50, 20, 0))
    cb = bootstrap_counts(50, 20, 0, block_length=7)
    assert np.all(cb.sum(1) == 50)
    assert bootstrap_counts(50, 0, 0).shape == (0, 50)
    with pytest.raises(ValueError, match="random_state"):
        bootstrap_counts(50, 20, None)
