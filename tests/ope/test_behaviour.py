"""Behaviour model: Freedman-Diaconis edges, conditional (not joint) probabilities, the density."""

from __future__ import annotations

import numpy as np
import pytest

from bsel.ope.behaviour import BehaviourModel, bin_index, freedman_diaconis_edges, pre_squash_edges


@pytest.mark.parametrize(
    "x",
    [
        np.random.default_rng(0).normal(0.3, 0.05, 500),
        np.random.default_rng(1).uniform(0.1, 1.0, 37),
        np.random.default_rng(2).exponential(1.0, 1000),
        np.full(20, 0.25),  # constant: numpy's [x - 0.5, x + 0.5]
        np.r_[np.full(30, 0.2), 0.5, 0.6],  # zero IQR, non-zero range: one bin
        np.array([0.3]),
        np.arange(24.0).repeat(5),
    ],
)
def test_fd_edges_match_numpy(x):
    np.testing.assert_allclose(freedman_diaconis_edges(x), np.histogram_bin_edges(x, "fd"), rtol=0, atol=1e-12)


def test_fd_edges_cap_and_errors():
    x = np.r_[np.linspace(0, 1e-6, 100), 1.0]  # tiny IQR next to a wide range
    assert len(np.histogram_bin_edges(x, "fd")) > 1000
    e = freedman_diaconis_edges(x, max_bins=10)
    np.testing.assert_allclose(e, np.linspace(x.min(), x.max(), 11))
    with pytest.raises(ValueError, match="at least one"):
        freedman_diaconis_edges([])
    with pytest.raises(ValueError, match="non-finite"):
        freedman_diaconis_edges([0.1, np.nan])


def test_bin_index_follows_numpy_histogram():
    x = np.random.default_rng(3).uniform(0, 1, 300)
    e = freedman_diaconis_edges(x)
    counts, _ = np.histogram(x, e)
    np.testing.assert_array_equal(np.bincount(bin_index(x, e), minlength=len(e) - 1), counts)
    assert bin_index([-5.0, 5.0], e).tolist() == [0, len(e) - 2]  # open outer bins


def test_pre_squash_edges():
    xe = pre_squash_edges(np.array([0.05, 0.1, 0.55, 1.0, 1.2]), open_ends=False)
    assert xe[0] == -np.inf and xe[1] == -np.inf and xe[3] == np.inf and xe[4] == np.inf
    assert xe[2] == pytest.approx(0.0)
    xo = pre_squash_edges(np.array([0.3, 0.55, 0.7]))
    assert xo[0] == -np.inf and xo[-1] == np.inf and xo[1] == pytest.approx(0.0)


def _two_cell_data():
    """Cell A (occupied = 0): 10 rows, all in the low action bin; cell B (occupied = 1): 90 rows spread out."""
    rng = np.random.default_rng(4)
    states = np.zeros((100, 6))
    states[10:, 5] = 1.0
    actions = np.r_[np.full(10, 0.15), rng.uniform(0.1, 1.0, 90)]
    return states, actions


def test_conditional_probability_sums_to_one_per_state_cell():
    states, actions = _two_cell_data()
    for smoothing in (0.0, 1.0, 5.0):
        m = BehaviourModel(state_dims=[5], smoothing=smoothing).fit(states, actions)
        np.testing.assert_allclose(m.table_.sum(1), 1.0)
        np.testing.assert_allclose(m.predict_proba(states).sum(1), 1.0)
        assert np.all(m.prob(states, actions) > 0)


def test_probability_is_conditional_not_joint():
    states, actions = _two_cell_data()
    m = BehaviourModel(state_dims=[5], smoothing=0.0).fit(states, actions)
    k0 = m.action_bins([0.15])[0]
    # All 10 rows of cell A are in bin k0: P(k0 | A) = 1; the joint frequency would be about 0.1.
    p_a = m.predict_proba(states[:1])[0]
    assert p_a[k0] == pytest.approx(1.0)
    joint = m.counts_[m.cells(states[:1])[0], k0] / len(actions)
    assert joint == pytest.approx(0.1)
    # Cell B: the frequencies within the 90 rows.
    kb = m.action_bins(actions[10:])
    np.testing.assert_allclose(m.predict_proba(states[10:11])[0], np.bincount(kb, minlength=m.n_action_bins_) / 90)


def test_smoothing_pulls_towards_the_marginal():
    states, actions = _two_cell_data()
    m = BehaviourModel(state_dims=[5], smoothing=10.0).fit(states, actions)
    k0 = m.action_bins([0.15])[0]
    n_a = 10
    expect = (n_a + 10.0 * m.marginal_[k0]) / (n_a + 10.0)
    assert m.predict_proba(states[:1])[0, k0] == pytest.approx(expect)
    u = BehaviourModel(state_dims=[5], smoothing=10.0, prior="uniform").fit(states, actions)
    assert u.predict_proba(states[:1])[0, k0] == pytest.approx((n_a + 10.0 / u.n_action_bins_) / (n_a + 10.0))


def test_density_integrates_to_one_and_is_finite_on_constant_actions():
    states, actions = _two_cell_data()
    m = BehaviourModel(state_dims=[5]).fit(states, actions)
    grid = np.linspace(-1.0, 2.0, 6001)
    for s in (states[0], states[50]):
        q = m.density(np.repeat(s[None, :], len(grid), 0), grid)
        assert np.trapezoid(q, grid) == pytest.approx(1.0, abs=1e-4)
    const = BehaviourModel().fit(states, np.full(100, 0.25))
    lq = const.log_density(states, np.full(100, 0.25))
    assert np.all(np.isfinite(lq))
    assert const.bandwidth_ == 0.01  # the floor
    assert np.allclose(np.exp(lq), 1 / (np.sqrt(2 * np.pi) * 0.01))
    assert const.n_action_bins_ == 1 and np.allclose(const.prob(states, np.full(100, 0.25)), 1.0)
    assert const.summary()["deterministic_logs"]


def test_unseen_cell_gets_prior_and_validation():
    states, actions = _two_cell_data()
    m = BehaviourModel(state_dims=[5]).fit(states, actions)
    far = np.zeros((1, 6))
    far[0, 5] = 7.0  # beyond the last edge: open bins put it in the last bin, a seen cell
    assert m.cells(far)[0] >= 0
    m2 = BehaviourModel(state_dims=[0, 5]).fit(states + np.r_[np.zeros(50), np.ones(50)][:, None], actions)
    unseen = np.zeros((1, 6))
    unseen[0, 0], unseen[0, 5] = 1.0, 0.0  # each bin seen, the combination never
    assert m2.cells(unseen)[0] == -1
    np.testing.assert_allclose(m2.predict_proba(unseen)[0], m2.marginal_)
    with pytest.raises(ValueError, match="smoothing"):
        BehaviourModel(smoothing=-1).fit(states, actions)
    with pytest.raises(ValueError, match="state_dims"):
        BehaviourModel(state_dims=[9]).fit(states, actions)
    with pytest.raises(RuntimeError, match="not fitted"):
        BehaviourModel().prob(states, actions)
