"""The building credit on plain arrays: unbiased for the one-zone question on a synthetic building whose truth is
known, a control variate that lowers the variance without moving the expectation, a baseline that never sees the
zone's own action; and the credit on real logs through compute_rewards / score_policies."""

from __future__ import annotations

import numpy as np
import pytest

from bsel.logs.loader import to_arrays
from bsel.ope import compute_rewards, score_policies
from bsel.ope.credit import (
    CREDITS,
    DEFAULT_CREDIT,
    BuildingCredit,
    building_steps,
    canonical_credit,
    context_features,
    zone_credits,
)

#: The synthetic building: Z zones, each zone's effect on the building ``-c_k (a - m_k)^2``; logged actions
#: uniform in [LO, HI] independently per zone and step; weather ``x_t`` moves the building by ``5 x_t``.
Z, N, LO, HI = 5, 3000, 0.2, 0.6
C = np.array([4.0, 2.0, 6.0, 3.0, 5.0])
M = np.array([0.3, 0.5, 0.4, 0.45, 0.35])


def synthetic(seed: int):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=N)
    a = rng.uniform(LO, HI, size=(N, Z))
    effects = -C * (a - M) ** 2
    building = 5.0 * x + 2.0 * x**2 + effects.sum(1) + rng.normal(scale=0.05, size=N)
    return building, a, np.column_stack([x, x**2])


def uniform_policy_truth(zone: int, centre: float, half: float) -> float:
    """``E[effect of zone]`` when the zone's action is uniform on ``[centre - half, centre + half]``."""
    return float(-C[zone] * ((centre - M[zone]) ** 2 + half**2 / 3))


def ipw_difference(credit: np.ndarray, a_z: np.ndarray, p1: tuple[float, float], p2: tuple[float, float]) -> float:
    """IPW estimate of ``V(p1) - V(p2)`` for two uniform policies inside the logged range (behaviour density
    ``1 / (HI - LO)``)."""

    def ipw(centre, half):
        w = ((np.abs(a_z - centre) <= half) / (2 * half)) * (HI - LO)
        return float(np.mean(w * credit))

    return ipw(*p1) - ipw(*p2)


def test_credit_names():
    assert DEFAULT_CREDIT in CREDITS and canonical_credit(" Building ") == "building"
    assert DEFAULT_CREDIT == "share"  # docs/CREDIT.md: the building credit ranks no better under site
    with pytest.raises(ValueError, match="unknown zone credit"):
        canonical_credit("marginal")


def test_building_credit_is_unbiased_and_the_control_variate_lowers_its_variance():
    zone, p1, p2 = 2, (0.4, 0.05), (0.3, 0.08)
    truth = uniform_policy_truth(zone, *p1) - uniform_policy_truth(zone, *p2)
    plain, cv, exact_cv, own = [], [], [], []
    for seed in range(60):
        building, a, ctx = synthetic(seed)
        for out, model, context in (
            (plain, BuildingCredit(control_variate=False), None),
            (cv, BuildingCredit(), ctx),
            (exact_cv, BuildingCredit(ridge=0.0), ctx),
        ):
            out.append(ipw_difference(model.fit(building, a, context).credit(zone), a[:, zone], p1, p2))
        own.append(ipw_difference(-C[zone] * (a[:, zone] - M[zone]) ** 2, a[:, zone], p1, p2))
    plain, cv, exact_cv = np.array(plain), np.array(cv), np.array(exact_cv)
    # Monte Carlo: the mean of 60 replicates is within 4 standard errors of the truth (the bound is the replicates'
    # own spread, so it holds on any CPU; a biased credit would miss by far more).
    for est in (plain, cv, exact_cv):
        assert abs(est.mean() - truth) < 4 * est.std(ddof=1) / np.sqrt(len(est))
    assert cv.var() < 0.05 * plain.var()  # weather and the other zones' variation removed
    # unpenalised, the baseline spans this building's model exactly: the credit is then about as precise as the
    # zone's own effect measured alone (the default ridge shrinks the weather's coefficient a little)
    assert exact_cv.std() < 2.0 * np.std(own) and exact_cv.var() < cv.var()


def test_baseline_never_sees_the_zones_own_action():
    building, a, ctx = synthetic(0)
    base = BuildingCredit().fit(building, a, ctx).baseline_
    changed = a.copy()
    changed[17, 3] = 0.59
    again = BuildingCredit().fit(building, changed, ctx).baseline_
    assert again[17, 3] == base[17, 3]  # row 17's fold was fitted on the other folds, zone 3's own terms dropped
    assert not np.allclose(again[17, [0, 1, 2, 4]], base[17, [0, 1, 2, 4]])  # the other zones' baselines see it


def test_other_zones_outcomes_in_the_baseline():
    # each zone's own outcome o_k (independent of the other zones' actions) moves the building: with the other zones'
    # outcomes in the baseline the credit of zone 0 loses their variance and keeps its expectation
    zone, p1, p2 = 0, (0.3, 0.05), (0.5, 0.08)
    truth = uniform_policy_truth(zone, *p1) - uniform_policy_truth(zone, *p2)
    with_actions, with_outcomes = [], []
    for seed in range(40):
        building, a, ctx = synthetic(seed)
        o = np.random.default_rng(1000 + seed).exponential(size=(N, Z, 1))
        building = building - 3.0 * o[:, :, 0].sum(1)
        for out, outcomes in ((with_actions, None), (with_outcomes, o)):
            credit = BuildingCredit().fit(building, a, ctx, outcomes=outcomes).credit(zone)
            out.append(ipw_difference(credit, a[:, zone], p1, p2))
    with_actions, with_outcomes = np.array(with_actions), np.array(with_outcomes)
    for est in (with_actions, with_outcomes):  # 4 Monte Carlo standard errors, as above
        assert abs(est.mean() - truth) < 4 * est.std(ddof=1) / np.sqrt(len(est))
    assert with_outcomes.var() < 0.5 * with_actions.var()
    with pytest.raises(ValueError, match="outcomes must be"):
        BuildingCredit().fit(building, a, ctx, outcomes=np.zeros((N, Z + 1, 1)))


def test_folds_by_group_and_no_control_variate():
    building, a, ctx = synthetic(1)
    days = np.repeat(np.arange(N // 100), 100)
    model = BuildingCredit(n_folds=5).fit(building, a, ctx, groups=days)
    assert model.credit_.shape == (N, Z) and np.all(np.isfinite(model.credit_)) and 0.9 < model.r2_ <= 1
    off = BuildingCredit(control_variate=False).fit(building, a)
    np.testing.assert_array_equal(off.credit_, np.repeat(building[:, None], Z, axis=1))
    assert np.isnan(off.r2_)


@pytest.mark.parametrize(
    ("kwargs", "args", "match"),
    [
        ({"n_folds": 1}, None, "n_folds"),
        ({"ridge": -1.0}, None, "ridge"),
        ({}, (np.zeros((3, 2)), np.zeros((3, 2))), r"building must be \[N\]"),
        ({}, (np.zeros(3), np.zeros(3)), r"actions must be \[N, Z\]"),
        ({}, (np.zeros(4), np.zeros((4, 2))), "too few"),
        ({}, (np.array([np.nan] * 20), np.zeros((20, 2))), "finite"),
    ],
)
def test_invalid_inputs(kwargs, args, match):
    building, a, _ = synthetic(0)
    with pytest.raises(ValueError, match=match):
        BuildingCredit(**kwargs).fit(*(args or (building, a)))


def test_groups_too_few_for_the_folds():
    building, a, _ = synthetic(0)
    with pytest.raises(ValueError, match="distinct groups"):
        BuildingCredit(n_folds=5).fit(building, a, groups=np.arange(N) % 3)


def test_context_features_use_only_what_is_known_before_the_step():
    n, z = 6, 2
    states = np.zeros((n, z, 6))
    states[:, :, 2] = np.arange(n)[:, None]  # hour
    rewards = np.arange(n * z, dtype=float).reshape(n, z)
    ts = np.datetime64("2017-01-06T00:00") + np.arange(n) * np.timedelta64(1, "D")  # Fri, Sat, Sun, Mon, ...
    f = context_features(states, ts, rewards)
    weekend = f[:, 3 + 24]
    np.testing.assert_array_equal(weekend, [0, 1, 1, 0, 0, 0])
    lag1, lag2, zone_lag = f[:, -z - 2], f[:, -z - 1], f[:, -z:]
    np.testing.assert_array_equal(lag1, np.r_[0, rewards.sum(1)[:-1]])
    np.testing.assert_array_equal(lag2, np.r_[0, 0, rewards.sum(1)[:-2]])
    np.testing.assert_array_equal(zone_lag, np.vstack([np.zeros(z), rewards[:-1]]))


def test_credits_of_real_logs(explore_logs, bank):
    steps = building_steps(explore_logs, "site")
    share = np.column_stack(
        [compute_rewards(to_arrays(explore_logs, z, include_hvac_off=True), "site") for z in steps.zones]
    )
    np.testing.assert_allclose(steps.building, share.sum(1), rtol=1e-12)  # sum of one order: float64 rounding
    credits = zone_credits(explore_logs, "site")
    plain = zone_credits(explore_logs, "site", control_variate=False)
    zone = steps.zones[0]
    data = to_arrays(explore_logs, zone)
    assert credits[zone].shape == (len(data),) and np.all(np.isfinite(credits[zone]))
    on = steps.hvac_on[:, 0]
    np.testing.assert_array_equal(plain[zone], steps.building[on])
    assert credits[zone].std() < plain[zone].std()
    outcomes = zone_credits(explore_logs, "site", others="outcomes")
    assert outcomes[zone].shape == credits[zone].shape and outcomes[zone].std() < credits[zone].std()
    # the credit is what the estimators score on; None keeps the share
    np.testing.assert_array_equal(compute_rewards(data, "site", credit=credits[zone]), credits[zone])
    same = score_policies("snipw", bank, data, reward="site", n_bootstrap=0, credit=compute_rewards(data, "site"))
    share_scores = score_policies("snipw", bank, data, reward="site", n_bootstrap=0)
    np.testing.assert_array_equal(same.scores, share_scores.scores)
    other = score_policies("snipw", bank, data, reward="site", n_bootstrap=0, credit=credits[zone])
    assert not np.allclose(other.scores, share_scores.scores)


def test_credit_errors(explore_logs):
    data = to_arrays(explore_logs, explore_logs.zones[0])
    with pytest.raises(ValueError, match="thesis reward"):
        compute_rewards(data, "heating", credit=np.zeros(len(data)))
    with pytest.raises(ValueError, match="expected"):
        compute_rewards(data, "site", credit=np.zeros(len(data) + 1))
    with pytest.raises(ValueError, match="non-finite"):
        compute_rewards(data, "site", credit=np.full(len(data), np.nan))
    with pytest.raises(ValueError, match="whole-building objective"):
        zone_credits(explore_logs, "heating")
    with pytest.raises(ValueError, match="others must be"):
        zone_credits(explore_logs, "site", others="zones")
    with pytest.raises(KeyError, match="not in the logs"):
        zone_credits(explore_logs, "site", zones=["Nowhere"])
