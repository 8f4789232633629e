"""GN* / SNIP*: returns, one batched backward pass == separate per-policy passes, ratios of one, finiteness."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bsel.logs import to_arrays
from bsel.ope import BehaviourModel, GradientProxy, actor_means, normalised_returns
from bsel.ope.gradient import _tanh_of_doubled
from bsel.ope.rewards import compute_rewards

from .conftest import make_bank


def test_normalised_returns_hand_computed():
    lr = np.log(np.array([[1.0, 2.0, 1.0]]))
    r = np.array([-1.0, -1.0, -2.0])
    g = np.array([-5.0, -4.0, -2.0])  # reverse cumsum of [-1, -2, -2]
    expect = (g - g.mean()) / g.std()
    np.testing.assert_allclose(normalised_returns(lr, r)[0], expect)
    # invariant to a common factor of the ratios (computed from max-shifted log-ratios: no overflow)
    np.testing.assert_allclose(normalised_returns(lr + 500.0, r)[0], expect)
    np.testing.assert_allclose(normalised_returns(lr - 5000.0, r)[0], expect)
    # constant returns (no reward at all) normalise to zero, not NaN
    assert np.all(normalised_returns(lr, np.zeros(3)) == 0)
    assert np.all(np.isfinite(normalised_returns(np.full((1, 3), -np.inf), r)))


def _reference(pol, states, actions, rewards, log_q, eps=0.2, max_log_ratio=20.0):
    """One policy, its own ZonePolicy module and a separate torch autograd pass."""
    obs = torch.tensor(states, dtype=torch.float32)
    log_pi = pol.log_prob(obs, torch.tensor(actions, dtype=torch.float32))  # Jacobian included
    log_rho = log_pi - torch.tensor(log_q, dtype=torch.float32)
    lr = log_rho.detach().double().numpy()
    rho = np.exp(lr - lr.max())
    g = np.cumsum((rho * rewards)[::-1])[::-1]
    g = (g - g.mean()) / g.std() if g.std() > 0 else np.zeros_like(g)
    adv = torch.tensor(g, dtype=torch.float32) - pol.value(obs).detach()
    lr_c = log_rho + (log_rho.clamp(-max_log_ratio, max_log_ratio) - log_rho).detach()
    ratio = torch.exp(lr_c)
    loss = -torch.minimum(ratio * adv, ratio.clamp(1 - eps, 1 + eps) * adv).mean()
    ws = [pol.actor[0].weight, pol.actor[2].weight, pol.actor[4].weight]
    grads = torch.autograd.grad(loss, ws)
    gn = sum(float(gr.norm()) for gr in grads)
    snip = sum(float((gr * w.detach()).abs().sum()) for gr, w in zip(grads, ws, strict=True))
    return gn, snip


@pytest.fixture(scope="module")
def zone_data(explore_logs):
    d = to_arrays(explore_logs, "Perimeter_bot_ZN_1")
    r = compute_rewards(d, "heating")
    lq = BehaviourModel().fit(d.states, d.actions).log_density(d.states, d.actions)
    return d, r, lq


@pytest.mark.parametrize("backend", ["fused", "autograd"])
def test_batched_gradients_equal_separate_per_policy_passes(zone_data, backend):
    d, r, lq = zone_data
    bank = make_bank(5, log_std=-1.0)
    bank.tensors["log_std"] = torch.tensor([-1.5, -1.0, -0.5, 0.0, 0.3])
    out = GradientProxy(backend=backend).score(bank, d.states, d.actions, r, lq)
    ref = np.array([_reference(bank.policy(i), d.states, d.actions, r, lq) for i in range(len(bank))])
    np.testing.assert_allclose(out.gn, ref[:, 0], rtol=2e-4)
    np.testing.assert_allclose(out.snip, ref[:, 1], rtol=2e-4)
    assert np.all(out.gn > 0) and np.all(out.snip > 0)


def test_fused_equals_autograd_with_biases(zone_data):
    d, r, lq = zone_data
    bank = make_bank(4)
    a = GradientProxy(include_biases=True).score(bank, d.states, d.actions, r, lq)
    b = GradientProxy(include_biases=True, backend="autograd").score(bank, d.states, d.actions, r, lq)
    w = GradientProxy().score(bank, d.states, d.actions, r, lq)
    np.testing.assert_allclose(a.gn, b.gn, rtol=1e-4)
    np.testing.assert_allclose(a.snip, b.snip, rtol=1e-4)
    assert np.all(a.gn >= w.gn)
    np.testing.assert_allclose(a.log_rho, b.log_rho, atol=1e-4)


def test_policy_equal_to_behaviour_gets_ratios_of_one(zone_data):
    d, r, _ = zone_data
    bank = make_bank(1)
    log_q = bank.log_prob(np.array(d.states), np.array(d.actions))[0].double().numpy()  # q = the policy's own density
    out = GradientProxy().score(bank, d.states, d.actions, r, log_q)
    np.testing.assert_allclose(np.exp(out.log_rho), 1.0, atol=1e-5)
    g = np.cumsum(r[::-1])[::-1]
    np.testing.assert_allclose(normalised_returns(out.log_rho, r)[0], (g - g.mean()) / g.std(), atol=1e-4)


def test_bank_is_not_modified_and_scores_are_deterministic(zone_data):
    d, r, lq = zone_data
    bank = make_bank(3)
    before = {k: v.clone() for k, v in bank.tensors.items()}
    for backend in ("fused", "autograd"):
        a = GradientProxy(backend=backend).score(bank, d.states, d.actions, r, lq)
        b = GradientProxy(backend=backend).score(bank, d.states, d.actions, r, lq)
        np.testing.assert_array_equal(a.gn, b.gn)
    for k, v in bank.tensors.items():
        assert not v.requires_grad
        assert torch.equal(v, before[k])


def test_finite_on_deterministic_logs_and_zero_rewards(logs):
    bank = make_bank(4)
    for zone in ("Core_bottom", "Perimeter_mid_ZN_2", "Perimeter_top_ZN_3"):  # no reheat; two values; reheat
        d = to_arrays(logs, zone)
        r = compute_rewards(d, "heating")
        lq = BehaviourModel().fit(d.states, d.actions).log_density(d.states, d.actions)
        out = GradientProxy().score(bank, d.states, d.actions, r, lq)
        assert np.all(np.isfinite(out.gn)) and np.all(np.isfinite(out.snip)) and np.all(out.gn >= 0)
        assert np.all(np.isfinite(out.log_rho))


@pytest.mark.parametrize(
    ("kw", "match"),
    [({"clip_eps": 0.0}, "clip_eps"), ({"max_ratio": -1.0}, "max_ratio"), ({"backend": "jax"}, "backend")],
)
def test_invalid_options(zone_data, kw, match):
    d, r, lq = zone_data
    with pytest.raises(ValueError, match=match):
        GradientProxy(**kw).score(make_bank(1), d.states, d.actions, r, lq)


def test_tanh_of_doubled_is_tanh_to_float32_rounding():
    z = torch.linspace(-12.0, 12.0, 200_001)
    got = _tanh_of_doubled(2.0 * z).double()
    err = (got - z.double().tanh()).abs().max().item()
    assert err < 2.5e-7  # an O(1) activation rounded to float32 (ulp 1.2e-7); tanh itself is within 3e-8


@pytest.mark.parametrize("var_scale", [1.0, 1e-4])
def test_fused_pass_means_are_actor_means_bit_for_bit(zone_data, var_scale):
    """The value estimators take mu from the gradient pass or from actor_means: the two must agree exactly, with
    the normalisation folded into the first layer (var_scale 1) and with clipped observations (1e-4); and both are
    PolicyBank.mean_pre_action up to the float32 rounding of the activations.

    Bound: each activation of the fused pass differs from torch's tanh by at most 2.5e-7
    (test_tanh_of_doubled_is_tanh_to_float32_rounding), a layer-1 error reaches layer 2 through ``W2`` (tanh' <= 1),
    so ``|d mu| <= sum_k |w3_k| (1 + sum_i |W2_ki|) 2.5e-7`` per policy; plus 1e-5 relative for the float32
    products' summation order."""
    d, r, lq = zone_data
    bank = make_bank(5)
    bank.tensors["obs_var"] = bank.tensors["obs_var"] * var_scale
    out = GradientProxy().score(bank, d.states, d.actions, r, lq)
    np.testing.assert_array_equal(out.mean_pre_action, actor_means(bank, d.states))
    mu = bank.mean_pre_action(torch.as_tensor(d.states, dtype=torch.float32)).double().numpy()
    w2, w3 = bank.tensors["actor_w2"].double().abs(), bank.tensors["actor_w3"].double().abs()
    bound = (w3[:, 0, :] * (1.0 + w2.sum(2))).sum(1).numpy() * 2.5e-7  # [P]
    diff = np.abs(out.mean_pre_action - mu)
    assert np.all(diff <= bound[:, None] + 1e-5 * np.abs(mu)), float((diff / bound[:, None]).max())
    assert not np.array_equal(out.mean_pre_action, mu) or var_scale != 1.0  # really another kernel
