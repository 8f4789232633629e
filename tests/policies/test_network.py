"""ZonePolicy and PolicyBank: shapes, ranges, densities, and bank == per-policy loop."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bsel.policies import PolicyBank, ZonePolicy
from bsel.spaces import ACTION_HIGH, ACTION_LOW, squash

torch.set_num_threads(1)


def _policy(seed: int, log_std: float = -0.3, scale: float = 30.0) -> ZonePolicy:
    pol = ZonePolicy(generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        pol.log_std.fill_(log_std)
        pol.actor[4].weight.mul_(scale)  # leave the near-zero initial output so actions differ between policies
        pol.actor[4].bias.fill_(0.1 * seed)
        pol.set_obs_stats(np.array([5.0, 200.0, 11.5, 40.0, 21.0, 0.5]), np.array([25.0, 4e4, 48.0, 100.0, 4.0, 0.25]))
    return pol


def _obs(n: int, seed: int = 0) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    obs = np.column_stack(
        [
            rng.normal(5, 5, n),
            rng.uniform(0, 800, n),
            rng.integers(0, 24, n),
            rng.uniform(20, 60, n),
            rng.normal(21, 2, n),
            rng.integers(0, 2, n),
        ]
    )
    return torch.as_tensor(obs, dtype=torch.float32)


def test_shapes_and_ranges():
    pol = _policy(0)
    obs = _obs(50)
    a = pol.act(obs, deterministic=True)
    assert a.shape == (50,)
    assert torch.all(a >= ACTION_LOW) and torch.all(a <= ACTION_HIGH)
    s = pol.act(obs, deterministic=False, generator=torch.Generator().manual_seed(1))
    assert s.shape == (50,) and torch.all(s >= ACTION_LOW) and torch.all(s <= ACTION_HIGH)
    assert pol.value(obs).shape == (50,)
    assert pol.log_prob(obs, a).shape == (50,)
    dist = pol.distribution(obs)
    assert dist.mean.shape == (50,)
    torch.testing.assert_close(squash(dist.mean), a)
    # numpy in, numpy out
    out = pol.act(obs.numpy()[:3])
    assert isinstance(out, np.ndarray) and out.shape == (3,)
    assert pol.log_std.shape == (1,) and pol.obs_mean.shape == (6,) and pol.obs_var.shape == (6,)


def test_normalisation_clips_like_vecnormalize():
    pol = ZonePolicy()
    pol.set_obs_stats(np.zeros(6), np.ones(6))
    z = pol.normalize(torch.tensor([[100.0, -100.0, 0.5, 0.0, 0.0, 0.0]]))
    torch.testing.assert_close(z[0, :3], torch.tensor([10.0, -10.0, 0.5 / np.sqrt(1 + 1e-8)], dtype=torch.float32))


def test_same_generator_seed_same_weights():
    a = ZonePolicy(generator=torch.Generator().manual_seed(3)).state_dict()
    b = ZonePolicy(generator=torch.Generator().manual_seed(3)).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_log_prob_is_a_density_on_the_action_interval():
    pol = _policy(1, log_std=0.2, scale=5.0)
    obs = _obs(3, seed=4)
    a = torch.linspace(ACTION_LOW, ACTION_HIGH, 200_001, dtype=torch.float64)[1:-1].float()
    for i in range(3):
        o = obs[i].expand(len(a), 6)
        dens = torch.exp(pol.log_prob(o, a)).detach().double()
        integral = torch.trapezoid(dens, a.double()).item()
        assert integral == pytest.approx(1.0, abs=2e-3)
    # against the finite difference of the CDF: P(a <= t) = Phi((logit(t) - mu) / std)
    dist = pol.distribution(obs[:1])
    mu, std = dist.mean.item(), dist.stddev.item()
    normal = torch.distributions.Normal(torch.tensor(mu, dtype=torch.float64), torch.tensor(std, dtype=torch.float64))

    def cdf(t: float) -> float:
        u = (t - ACTION_LOW) / (ACTION_HIGH - ACTION_LOW)
        return normal.cdf(torch.tensor(np.log(u) - np.log1p(-u), dtype=torch.float64)).item()

    h = 1e-5
    for t in (0.15, 0.4, 0.55, 0.9):
        fd = (cdf(t + h) - cdf(t - h)) / (2 * h)
        lp = pol.log_prob(obs[:1], torch.tensor([t])).item()
        assert np.exp(lp) == pytest.approx(fd, rel=1e-3)


def _bank(n: int = 5):
    pols = [_policy(i) for i in range(n)]
    return pols, PolicyBank.from_policies(pols, ids=[f"p{i}" for i in range(n)])


@pytest.mark.parametrize("extreme", [False, True])
def test_bank_matches_per_policy_loop(extreme):
    pols, bank = _bank()
    obs = _obs(40)
    if extreme:  # forces the clipped (unfolded) first-layer path for some policies
        obs[0, 1] = 1e5
    acts = torch.rand(40, generator=torch.Generator().manual_seed(0)) * 0.9 + 0.1
    with torch.no_grad():
        det = bank.deterministic_action(obs)
        lp = bank.log_prob(obs, acts)
        val = bank.value(obs)
        mean = bank.mean_pre_action(obs)
        for i, pol in enumerate(pols):
            torch.testing.assert_close(det[i], pol.act(obs), rtol=1e-5, atol=1e-5)
            torch.testing.assert_close(lp[i], pol.log_prob(obs, acts), rtol=1e-4, atol=1e-4)
            torch.testing.assert_close(val[i], pol.value(obs), rtol=1e-5, atol=1e-5)
            torch.testing.assert_close(mean[i], pol.mean_pre_action(obs), rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(bank.std, torch.stack([p.std[0] for p in pols]))
        # per-policy observations and per-policy actions
        obs_p = torch.stack([_obs(40, seed=10 + i) for i in range(len(pols))])
        acts_p = acts.expand(len(pols), 40).flip(1)
        lp_p = bank.log_prob(obs_p, acts_p)
        for i, pol in enumerate(pols):
            torch.testing.assert_close(lp_p[i], pol.log_prob(obs_p[i], acts_p[i]), rtol=1e-4, atol=1e-4)
    assert bank.normalize(obs).shape == (5, 40, 6)
    assert len(bank) == 5 and bank.ids == [f"p{i}" for i in range(5)]
    # the control loop's NumPy form: policy p at its own observation, clipped rows included when extreme
    rows = obs_p[:, 0].clone()
    if extreme:
        rows[1, 1] = -1e6
    actor = bank.row_actor()
    got = actor(rows.numpy().astype(float))
    assert got.shape == (5,) and len(actor) == 5
    for i, pol in enumerate(pols):
        assert got[i] == pytest.approx(float(pol.act(rows[i : i + 1])[0]), abs=1e-6)


def test_bank_per_policy_gradients_in_one_backward():
    pols, bank = _bank(4)
    obs = _obs(30)
    acts = torch.rand(30, generator=torch.Generator().manual_seed(2)) * 0.9 + 0.1
    adv = torch.randn(30, generator=torch.Generator().manual_seed(3))
    params = bank.parameters_for_grad()
    assert [tuple(w.shape) for w in params] == [(4, 64, 6), (4, 64, 64), (4, 1, 64)]
    loss = -(bank.log_prob(obs, acts) * adv).mean(1)  # [P] independent losses
    loss.sum().backward()
    for i, pol in enumerate(pols):
        pol.zero_grad()
        (-(pol.log_prob(obs, acts) * adv).mean()).backward()
        for w, layer in zip(params, (pol.actor[0], pol.actor[2], pol.actor[4]), strict=True):
            torch.testing.assert_close(w.grad[i], layer.weight.grad, rtol=1e-4, atol=1e-6)
    bank.detach_()
    assert not any(t.requires_grad for t in bank.tensors.values())


def test_bank_subset_policy_and_state_dict_round_trip():
    pols, bank = _bank(5)
    obs = _obs(20)
    with torch.no_grad():
        full = bank.deterministic_action(obs)
        sub = bank.subset([3, 1])
        assert sub.ids == ["p3", "p1"]
        torch.testing.assert_close(sub.deterministic_action(obs), full[[3, 1]])
        assert len(bank.subset(np.array([True, False, True, False, False]))) == 2
        assert len(bank.subset(slice(1, 4))) == 3
        again = PolicyBank.from_state_dict(bank.to_state_dict(), bank.ids)
        assert torch.equal(again.deterministic_action(obs), full)
        torch.testing.assert_close(bank.policy(2).act(obs), pols[2].act(obs))
        both = PolicyBank.concat([bank.subset([0]), bank.subset([4])])
        assert both.ids == ["p0", "p4"]


def test_bank_rejects_bad_shapes():
    _, bank = _bank(2)
    with pytest.raises(ValueError, match="obs must be"):
        bank.deterministic_action(torch.zeros(5, 4))
    with pytest.raises(ValueError, match="obs must be"):
        bank.deterministic_action(torch.zeros(3, 5, 6))
    sd = bank.to_state_dict()
    del sd["log_std"]
    with pytest.raises(KeyError, match="log_std"):
        PolicyBank.from_state_dict(sd)
