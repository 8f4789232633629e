"""BatchedPPO on a toy contextual-bandit-like task: learning, determinism, diversity, bookkeeping."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from bsel.policies import BatchedPPO, PolicyBank, PPOConfig, ZonePolicy

torch.set_num_threads(1)
Z = 3
EPISODE = 16


def _target(obs: np.ndarray) -> np.ndarray:
    """Best action per zone: two constants and one that follows the first state variable."""
    return np.array([0.25, 0.85, 0.55 + 0.3 * np.tanh(obs[2, 0])])


def _run(cfg: PPOConfig, steps: int, refs=None, env_seed: int = 0) -> BatchedPPO:
    ppo = BatchedPPO(Z, cfg, zone_names=["a", "b", "c"])
    if refs is not None:
        ppo.set_diversity_references(refs)
    rng = np.random.default_rng(env_seed)
    for t in range(steps):
        obs = rng.normal(size=(Z, 6)) * np.array([1, 100, 5, 10, 2, 0.5]) + np.array([0, 300, 12, 40, 21, 0.5])
        obs_unit = (obs - np.array([0, 300, 12, 40, 21, 0.5])) / np.array([1, 100, 5, 10, 2, 0.5])
        a = ppo.act(obs)
        ppo.observe(-3.0 * (a - _target(obs_unit)) ** 2, done=(t + 1) % EPISODE == 0)
    return ppo


def _test_states(n: int = 256) -> np.ndarray:
    rng = np.random.default_rng(123)
    unit = rng.normal(size=(n, Z, 6))
    return unit, unit * np.array([1, 100, 5, 10, 2, 0.5]) + np.array([0, 300, 12, 40, 21, 0.5])


def _error(bank: PolicyBank) -> np.ndarray:
    unit, obs = _test_states()
    acts = np.stack(
        [bank.deterministic_action(torch.tensor(obs[:, i], dtype=torch.float32))[i].numpy() for i in range(Z)], 1
    )  # [n, Z]
    targets = np.stack([_target(u) for u in unit])
    return np.mean((acts - targets) ** 2, 0)


CFG = PPOConfig(n_steps=256, batch_size=64, n_epochs=5, learning_rate=3e-3, gamma=0.5, seed=0)


def test_learns_toy_task():
    ppo = BatchedPPO(Z, CFG)
    before = _error(ppo.export_bank())
    ppo = _run(CFG, 3072)
    after = _error(ppo.export_bank())
    assert np.all(after < 0.4 * before), (before, after)
    h = ppo.history
    assert len(h) == 12 and h[-1]["timesteps"] == 3072
    first, last = np.array(h[0]["mean_episode_return"]), np.array(h[-1]["mean_episode_return"])
    assert np.all(last > first)
    for key in ("policy_loss", "value_loss", "diversity", "approx_kl", "explained_variance", "std"):
        assert len(h[-1][key]) == Z
    assert len(ppo.episode_returns) == 3072 // EPISODE


def test_same_seed_same_weights():
    cfg = PPOConfig(n_steps=64, batch_size=32, n_epochs=2, seed=7)
    a, b = _run(cfg, 200).export_bank(), _run(cfg, 200).export_bank()
    for k, v in a.to_state_dict().items():
        assert torch.equal(v, b.to_state_dict()[k]), k
    c = _run(PPOConfig(n_steps=64, batch_size=32, n_epochs=2, seed=8), 200).export_bank()
    assert not torch.equal(a.tensors["actor_w1"], c.tensors["actor_w1"])


def test_export_policies_freeze_statistics():
    ppo = _run(PPOConfig(n_steps=64, batch_size=32, n_epochs=1, seed=1), 100)
    pols = ppo.export_policies()
    assert len(pols) == Z and all(isinstance(p, ZonePolicy) for p in pols)
    np.testing.assert_allclose(pols[1].obs_mean.numpy(), ppo.obs_rms.mean[1], rtol=1e-6)
    _, obs = _test_states(8)
    for i, pol in enumerate(pols):
        np.testing.assert_allclose(pol.act(obs[:, i]), [ppo.predict(o)[i] for o in obs], atol=1e-5)
    vs = ppo.visited_states()
    assert vs.shape == (Z, 100, 6)


def test_diversity_pushes_away_from_reference():
    ref = _run(CFG, 1536).export_bank()
    refs = [ref.subset([i]) for i in range(Z)]
    cfg0 = dataclasses.replace(CFG, seed=1, diversity_weight=0.0)
    cfg1 = dataclasses.replace(CFG, seed=1, diversity_weight=1.0)
    p0 = _run(cfg0, 1536, refs).export_bank()
    p1 = _run(cfg1, 1536, refs).export_bank()
    _, obs = _test_states()

    def gap(bank):
        out = []
        for i in range(Z):
            o = torch.tensor(obs[:, i], dtype=torch.float32)
            diff = bank.deterministic_action(o)[i] - ref.deterministic_action(o)[i]
            out.append(diff.abs().mean().item())
        return np.mean(out)

    g0, g1 = gap(p0), gap(p1)
    assert g1 > 3 * g0 and g1 > 0.1, (g0, g1)


@pytest.mark.parametrize("through_std", [False, True])
def test_diversity_gradient_reaches_the_std_only_when_asked(through_std):
    """By default D moves the action mean only: the log-std gets no gradient from it (otherwise the cheapest
    way to raise the density ratio is to narrow the Gaussian, which changes no deterministic action)."""
    ref = BatchedPPO(Z, dataclasses.replace(CFG, seed=5)).export_bank()
    cfg = dataclasses.replace(CFG, seed=2, diversity_weight=1.0, diversity_through_std=through_std)
    ppo = BatchedPPO(Z, cfg)
    ppo.set_diversity_references([ref.subset([i]) for i in range(Z)])
    x = torch.randn(Z, 32, generator=torch.Generator().manual_seed(0))
    mean = torch.full((Z, 32), 0.3, requires_grad=True)  # the reference (fresh weights) has mean 0 at obs 0
    log_std = ppo.params["log_std"]
    obs = torch.zeros(Z, 32, 6)
    ref_logp = ref.log_prob_pre_action(obs, x)
    d = ppo.diversity_term(x, mean, log_std, ref_logp, torch.ones(Z, 32))
    assert d.shape == (Z,) and torch.all(d >= 1.0)
    d.sum().backward()
    assert mean.grad.abs().sum() > 0
    if through_std:
        assert log_std.grad.abs().sum() > 0
    else:
        assert log_std.grad is None or torch.all(log_std.grad == 0)


def test_load_policies_continues_from_exported_ones():
    trained = _run(PPOConfig(n_steps=64, batch_size=32, n_epochs=1, seed=1), 200)
    bank = trained.export_bank()
    fresh = BatchedPPO(Z, PPOConfig(n_steps=64, batch_size=32, n_epochs=1, seed=9))
    fresh.load_policies(bank, steps_seen=200, visited_states=trained.visited_states())
    _, obs = _test_states(8)
    for o in obs:
        np.testing.assert_allclose(fresh.predict(o), trained.predict(o), atol=1e-6)
    np.testing.assert_allclose(fresh.obs_rms.mean, trained.obs_rms.mean, rtol=1e-6)
    assert fresh.obs_rms.count == 200
    np.testing.assert_array_equal(fresh.visited_states(), trained.visited_states())
    with pytest.raises(ValueError, match="policies for 3 zones"):
        fresh.load_policies(bank.subset([0]), steps_seen=10)


def test_alternation_and_shapes_are_checked():
    ppo = BatchedPPO(Z, PPOConfig(n_steps=8, batch_size=4, n_epochs=1))
    with pytest.raises(RuntimeError, match="without a preceding act"):
        ppo.observe(np.zeros(Z), False)
    with pytest.raises(ValueError, match=r"obs must be \[3, 6\]"):
        ppo.act(np.zeros((2, 6)))
    ppo.act(np.zeros((Z, 6)))
    with pytest.raises(RuntimeError, match="twice"):
        ppo.act(np.zeros((Z, 6)))
    with pytest.raises(ValueError, match="rewards must be"):
        ppo.observe(np.zeros(Z + 1), False)
    with pytest.raises(ValueError, match="gamma"):
        PPOConfig(gamma=1.5)
    with pytest.raises(ValueError, match="reference entries"):
        ppo.set_diversity_references([None])


def test_zones_are_independent():
    """Changing one zone's rewards leaves the other zones' updated weights bit-identical."""
    cfg = PPOConfig(n_steps=32, batch_size=8, n_epochs=2, seed=3)
    runs = []
    for bump in (0.0, 5.0):
        ppo = BatchedPPO(Z, cfg)
        rng = np.random.default_rng(0)
        for t in range(64):
            ppo.act(rng.normal(size=(Z, 6)))
            r = -rng.random(Z)
            r[0] *= 1.0 + bump
            ppo.observe(r, done=(t + 1) % 16 == 0)
        runs.append(ppo.export_bank().to_state_dict())
    assert not torch.equal(runs[0]["actor_w2"][0], runs[1]["actor_w2"][0])
    for k in runs[0]:
        if k not in ("obs_mean", "obs_var"):
            assert torch.equal(runs[0][k][1:], runs[1][k][1:]), k
