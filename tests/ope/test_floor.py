"""OPE of the clipped policy max(action, floor) (``action_floor``): each method, the invariance below the floor,
no change without a floor or with one below the action range, and the floor's checks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bsel.errors import InputError
from bsel.logs import to_arrays
from bsel.ope import METHODS, GradientProxy, rank_zones, score_methods
from bsel.ope.api import _ZoneContext
from bsel.ope.floor import floor_bins, pre_action_floor
from bsel.ope.rewards import compute_rewards
from bsel.policies import PolicyBank
from bsel.spaces import ACTION_LOW, to_action

from .conftest import make_bank, make_policy

ZONE = "Perimeter_bot_ZN_1"
#: A floor inside the logged actions of the zone (0.16 to 0.26 in B_Denver_jan_explore.csv).
FLOOR = 0.2
MAPS = {"sigmoid": False, "clip": True, "mixed": None}


@pytest.fixture(scope="module")
def zone(explore_logs):
    return to_arrays(explore_logs, ZONE)


def _with_map(bank: PolicyBank, which: str) -> PolicyBank:
    flag = MAPS[which]
    flags = [i % 2 == 1 for i in range(len(bank))] if flag is None else [flag] * len(bank)
    return PolicyBank(dict(bank.tensors), list(bank.ids), flags)


#: (bias, log_std) of two policies held below ``FLOOR`` per action map: means a few tenths apart, spread by the
#: state by ~0.01, and standard deviations small enough that their Gaussians stay far below the floor.
_LOW = {False: ((-3.0, -4.0), (-4.0, -3.5)), True: ((-0.9, -0.95), (-6.0, -5.5))}


def _below_floor_bank(which: str) -> PolicyBank:
    """Two policies whose deterministic actions vary with the state but stay below ``FLOOR`` on every state, then
    two ordinary ones; ``mixed``: the first on the sigmoid map, the second on the clip map."""
    flags = [MAPS[which]] * 2 if which != "mixed" else [False, True]
    pols = [make_policy(1 + i, log_std=_LOW[f][1][i], scale=0.3, bias=_LOW[f][0][i]) for i, f in enumerate(flags)]
    pols += [make_policy(3), make_policy(4)]
    bank = PolicyBank.from_policies(pols, ["low_a", "low_b", "p3", "p4"])
    return PolicyBank(dict(bank.tensors), list(bank.ids), flags + [False, True])


@pytest.mark.parametrize("which", list(MAPS))
def test_none_and_floor_below_range_leave_scores_unchanged(zone, which):
    bank = _with_map(make_bank(6), which)
    base = score_methods(METHODS, bank, zone, n_bootstrap=30)
    same = score_methods(METHODS, bank, zone, n_bootstrap=30, action_floor=None)
    for floor in (0.0, ACTION_LOW):  # at or below the action range: no policy is ever raised
        low = score_methods(METHODS, bank, zone, n_bootstrap=30, action_floor=floor)
        for m in METHODS:
            np.testing.assert_array_equal(same[m].scores, base[m].scores)  # the same code path
            np.testing.assert_allclose(low[m].scores, base[m].scores, rtol=1e-12, atol=0)
            np.testing.assert_allclose(low[m].diagnostics["ci_low"], base[m].diagnostics["ci_low"], rtol=1e-12)
            assert low[m].info["action_floor"] == floor and base[m].info["action_floor"] is None


@pytest.mark.parametrize("which", list(MAPS))
def test_policies_below_the_floor_score_the_same(zone, which):
    bank = _below_floor_bank(which)
    mu = _ZoneContext(bank, zone, "heating", 0, 0, {}, ["gk"]).mu
    a_e = to_action(mu, bank.clipped.numpy()[:, None])
    assert (a_e[:2] < FLOOR).all() and not np.array_equal(a_e[0], a_e[1])
    x_f = np.where(bank.clipped.numpy()[:2, None], pre_action_floor(FLOOR, True), pre_action_floor(FLOOR, False))
    z = (x_f - mu[:2]) / bank.std.detach().double().numpy()[:2, None]
    assert z.min() > 12
    free = score_methods(METHODS, bank, zone, n_bootstrap=30)
    clip = score_methods(METHODS, bank, zone, n_bootstrap=30, action_floor=FLOOR)
    for m in METHODS:
        # GK: both deterministic actions are the floor on every row, the same numbers exactly. GN*/SNIP*: the
        # clipped mean has no gradient anywhere, both exactly 0. IPW/SNIPW evaluate the stochastic clipped
        # policies; they differ only by the Gaussians' mass above the floor's bin, a normal tail beyond the z
        # checked above (Phi(-12) < 2e-33), so rtol 1e-12 is float64 rounding of the same sums.
        np.testing.assert_allclose(clip[m].scores[0], clip[m].scores[1], rtol=1e-12, atol=0)
        assert not np.allclose(clip[m].scores[:2], free[m].scores[:2], rtol=1e-6, atol=0), m
    for m in ("gk", "gn", "snip"):  # unclipped, the two policies differ
        assert not np.isclose(free[m].scores[0], free[m].scores[1], rtol=1e-9, atol=0), m
    assert clip["gn"].scores[0] == 0.0 and clip["snip"].scores[1] == 0.0
    # the ordinary policies are raised on some rows only and keep a gradient
    assert (clip["gn"].scores[2:] > 0).all()


def test_gk_scores_the_clipped_deterministic_action(zone):
    bank = make_bank(6)
    clip = score_methods(["gk"], bank, zone, reward="heating", n_bootstrap=0, action_floor=FLOOR)["gk"]
    ctx = _ZoneContext(bank, zone, "heating", 0, 0, {}, ["gk"])
    a_e = np.maximum(to_action(ctx.mu), FLOOR)
    d = (a_e - zone.actions[None, :]) / 0.3
    w = np.exp(-0.5 * d * d - ctx.log_q[None, :])
    r = compute_rewards(zone, "heating")
    np.testing.assert_allclose(clip.scores, (w * r).sum(1) / w.sum(1), rtol=1e-9)


@pytest.mark.parametrize("which", ["sigmoid", "clip"])
def test_binned_mass_is_the_clipped_policys(zone, which):
    """The IPW/SNIPW mass of the logged bin against samples of max(action, floor) binned the same way."""
    bank = _with_map(make_bank(3), which)
    ctx = _ZoneContext(bank, zone, "heating", 0, 0, {"open_ends": False}, ["ipw"], action_floor=FLOOR)
    log_pe = ctx.binned_log_weights[1]
    beh = ctx.behaviour
    edges, rows = beh.action_edges_, np.linspace(0, ctx.n - 1, 12).astype(int)
    rng = np.random.default_rng(0)
    sigma = bank.std.detach().double().numpy()
    for p in range(len(bank)):
        x = ctx.mu[p, rows][:, None] + sigma[p] * rng.standard_normal((len(rows), 200_000))
        a = np.maximum(to_action(x, bool(bank.clipped[p])), FLOOR)
        k = beh.action_bin_of_row_[rows][:, None]
        inside = (a >= edges[k]) & ((a < edges[k + 1]) | ((k == len(edges) - 2) & (a <= edges[-1])))
        np.testing.assert_allclose(np.exp(log_pe[p, rows]), inside.mean(1), atol=5e-3)
    assert (floor_bins(np.array([FLOOR]), edges, False) >= 0).all()


def test_mass_conserved_over_bins_with_open_ends(zone):
    """With open ends the clipped policy's masses over the K bins still sum to 1 on every row."""
    bank = make_bank(3)
    ctx = _ZoneContext(bank, zone, "heating", 0, 0, {}, ["ipw"], action_floor=FLOOR)
    beh = ctx.behaviour
    k_all = len(beh.action_edges_) - 1
    total = np.zeros((len(bank), ctx.n))
    for k in range(k_all):
        beh.action_bin_of_row_ = np.full(ctx.n, k)
        ctx._binned_lw = None
        total += np.exp(ctx.binned_log_weights[1])
    np.testing.assert_allclose(total, 1.0, atol=1e-12)


@pytest.mark.parametrize("which", ["sigmoid", "mixed"])
def test_gradient_fused_equals_autograd_with_floor(zone, which):
    bank = _with_map(make_bank(6), which)
    r = compute_rewards(zone, "heating")
    lq = np.zeros(len(r))
    f = np.where(np.arange(len(r)) % 2 == 0, 0.3, 0.25)  # a per-row floor, above most of these actions
    a = GradientProxy(backend="fused").score(bank, zone.states, zone.actions, r, lq, action_floor=f)
    b = GradientProxy(backend="autograd").score(bank, zone.states, zone.actions, r, lq, action_floor=f)
    np.testing.assert_allclose(a.gn, b.gn, rtol=1e-4)
    np.testing.assert_allclose(a.snip, b.snip, rtol=1e-4)
    np.testing.assert_allclose(a.coverage, b.coverage)
    free = GradientProxy().score(bank, zone.states, zone.actions, r, lq)
    assert not np.allclose(a.gn, free.gn)
    np.testing.assert_array_equal(a.mean_pre_action, free.mean_pre_action)  # the value estimators' unclipped means


def test_per_row_floor_and_hvac_off_rows(explore_logs):
    data = to_arrays(explore_logs, ZONE, include_hvac_off=True)
    bank = make_bank(4)
    n = len(data.actions)
    per_row = np.full(n, FLOOR)
    a = score_methods(METHODS, bank, data, n_bootstrap=0, action_floor=per_row, include_hvac_off=False)
    b = score_methods(METHODS, bank, data, n_bootstrap=0, action_floor=FLOOR, include_hvac_off=False)
    for m in METHODS:
        np.testing.assert_array_equal(a[m].scores, b[m].scores)
    with pytest.raises(InputError, match=rf"\[{n}\] per-row floors"):
        score_methods(["gk"], bank, data, action_floor=per_row[:-1])
    with pytest.raises(InputError, match="row 3 is 1.5"):
        bad = per_row.copy()
        bad[3] = 1.5
        score_methods(["gk"], bank, data, action_floor=bad)
    with pytest.raises(InputError, match="expected a fraction"):
        score_methods(["gk"], bank, data, action_floor=float("nan"))


def test_rank_zones_takes_floors_per_zone(explore_logs):
    bank = make_bank(4)
    zones = [to_arrays(explore_logs, z) for z in explore_logs.zones[:2]]
    floors = {zones[0].zone: FLOOR, zones[1].zone: None}
    torch.set_num_threads(1)
    both = rank_zones(["gk"], bank, zones, n_bootstrap=0, action_floor=floors, workers=2)
    for data in zones:
        one = score_methods(["gk"], bank, data, n_bootstrap=0, action_floor=floors[data.zone])["gk"]
        np.testing.assert_array_equal(both.loc[both["zone"] == data.zone, "score"], one.scores)


def test_pre_action_floor_maps_the_floor():
    f = np.array([0.0, 0.1, 0.2, 0.55, 1.0])
    for clipped in (False, True):
        x = pre_action_floor(f, clipped)
        assert x[0] == x[1] == -np.inf and x[-1] == np.inf
        np.testing.assert_allclose(to_action(x[2:4], clipped), f[2:4], rtol=1e-12)
