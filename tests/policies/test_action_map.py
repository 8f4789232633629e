"""The two action maps (bsel.spaces): the clipped Gaussian beside the sigmoid squashing, through every layer.

A bank that mixes both maps must give each policy exactly what it gives alone (actions, densities, OPE scores,
the control loop's NumPy actor, the ONNX export), a library must keep the flag through save and load, and a
library of sigmoid policies must read and digest as before the flag existed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from bsel.logs import load_logs, to_arrays
from bsel.ope import METHODS, score_policies
from bsel.policies import PolicyBank, PolicyLibrary, ZonePolicy
from bsel.policies.bank import CLIPPED_KEY
from bsel.policies.library import save_run
from bsel.policies.ppo import BatchedPPO, PPOConfig
from bsel.policies.train import TrainConfig
from bsel.spaces import (
    ACTION_HIGH,
    ACTION_LOW,
    LOG_BOX_JACOBIAN,
    box_action,
    box_pre_action,
    log_jacobian,
    squash,
    to_action,
    to_pre_action,
)
from tests.ope.conftest import OBS_MEAN, OBS_VAR, SAMPLE_LOGS

torch.set_num_threads(1)
RNG = np.random.default_rng(0)
OBS = (OBS_MEAN + np.sqrt(OBS_VAR) * RNG.standard_normal((40, 6))).astype(np.float32)


def _policy(seed: int, clipped: bool, bias: float) -> ZonePolicy:
    pol = ZonePolicy(generator=torch.Generator().manual_seed(seed), clipped=clipped)
    with torch.no_grad():
        pol.log_std.fill_(-1.0)
        pol.actor[4].weight.mul_(30.0)  # actions that vary with the state, and pass the bounds for the clip map
        pol.actor[4].bias.fill_(bias)
        pol.set_obs_stats(OBS_MEAN, OBS_VAR)
    return pol


def _mixed_bank() -> PolicyBank:
    flags = [False, True, False, True, True, False]
    biases = [-1.5, -1.2, 0.4, 0.0, 0.9, -0.3]
    pols = [_policy(i, f, b) for i, (f, b) in enumerate(zip(flags, biases, strict=True))]
    return PolicyBank.from_policies(pols, [f"p{i}" for i in range(len(pols))])


def test_the_clip_map_is_the_rescaled_box_and_sits_on_the_bounds():
    x = np.array([-3.0, -1.0, 0.0, 0.5, 1.0, 2.0])
    np.testing.assert_allclose(box_action(x), [0.1, 0.1, 0.55, 0.775, 1.0, 1.0])
    a = np.array([0.1, 0.3, 0.55, 1.0])
    np.testing.assert_allclose(box_action(box_pre_action(a)), a, atol=1e-12)
    assert np.all(log_jacobian(x, True) == LOG_BOX_JACOBIAN)
    assert LOG_BOX_JACOBIAN == pytest.approx(math.log((ACTION_HIGH - ACTION_LOW) / 2))
    # per-element flags pick each map; a plain False is the sigmoid map unchanged
    flags = np.array([True, False, True, False, True, False])
    np.testing.assert_allclose(to_action(x, flags), np.where(flags, box_action(x), squash(x)))
    np.testing.assert_array_equal(to_action(x, False), squash(x))
    t = torch.tensor(x)
    np.testing.assert_allclose(
        to_pre_action(to_action(t, torch.tensor(flags)), torch.tensor(flags))[2], 0.0, atol=1e-12
    )


def test_a_clipped_policy_density_is_the_gaussian_on_the_rescaled_box():
    pol = _policy(3, True, 0.2)
    a = np.array([0.15, 0.3, 0.6, 0.95])
    obs = OBS[:4]
    with torch.no_grad():
        mu = pol.mean_pre_action(torch.as_tensor(obs)).numpy().astype(float)
    x = 2 * (a - ACTION_LOW) / (ACTION_HIGH - ACTION_LOW) - 1
    sd = math.exp(-1.0)
    expected = -0.5 * ((x - mu) / sd) ** 2 - math.log(sd) - 0.5 * math.log(2 * math.pi) - LOG_BOX_JACOBIAN
    np.testing.assert_allclose(pol.log_prob(obs, a), expected, rtol=1e-5)
    np.testing.assert_allclose(pol.act(obs), box_action(mu), atol=1e-6)


def test_a_mixed_bank_gives_each_policy_what_it_gives_alone():
    bank = _mixed_bank()
    assert bank.clipped.tolist() == [False, True, False, True, True, False]
    det = bank.deterministic_action(OBS).numpy()
    actions = RNG.uniform(0.1, 1.0, len(OBS)).astype(np.float32)
    logp = bank.log_prob(OBS, actions).numpy()
    for i in range(len(bank)):
        pol = bank.policy(i)
        assert pol.clipped == bool(bank.clipped[i])
        np.testing.assert_allclose(det[i], pol.act(OBS), atol=1e-6)
        np.testing.assert_allclose(logp[i], pol.log_prob(OBS, actions), rtol=1e-5, atol=1e-5)
    # the clipped policies with a mean past the lower bound sit exactly on it somewhere
    assert (det[bank.clipped.numpy()] == np.float32(ACTION_LOW)).any()
    # the control loop's NumPy actor, at per-policy observations
    rows = OBS[: len(bank)].astype(float)
    np.testing.assert_allclose(bank.row_actor()(rows), det[np.arange(len(bank)), np.arange(len(bank))], atol=1e-6)
    # subset, concat, clone and the state dict keep the flags
    sub = bank.subset([1, 2])
    assert sub.clipped.tolist() == [True, False]
    assert PolicyBank.concat([sub, bank.subset([0])]).clipped.tolist() == [True, False, False]
    again = PolicyBank.from_state_dict(bank.to_state_dict(), bank.ids)
    assert again.clipped.tolist() == bank.clipped.tolist()
    assert CLIPPED_KEY not in bank.subset([0, 2]).to_state_dict()  # sigmoid only: the state dict as before


@pytest.mark.parametrize("method", METHODS)
def test_ope_scores_a_mixed_bank_as_its_parts(method):
    zone = to_arrays(load_logs(SAMPLE_LOGS / "B_Denver_jan_explore.csv"), "Perimeter_bot_ZN_1")
    bank = _mixed_bank()
    mixed = score_policies(method, bank, zone, n_bootstrap=0)
    for flag in (False, True):
        idx = np.flatnonzero(bank.clipped.numpy() == flag)
        part = score_policies(method, bank.subset(idx), zone, n_bootstrap=0)
        np.testing.assert_allclose(mixed.scores[idx], part.scores, rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(
            mixed.diagnostics["coverage"].to_numpy()[idx], part.diagnostics["coverage"].to_numpy(), rtol=1e-6
        )


def test_the_library_keeps_the_flag_and_sigmoid_digests_are_unchanged(tmp_path):
    bank = _mixed_bank()
    rows = [
        dict(zone=f"Z{i}", variant="base", diversity_weight=0.0, seed=0, episodes=1, final_return=0.0)
        for i in range(len(bank))
    ]
    states = np.zeros((len(bank), 3, 6), np.float32)
    save_run(tmp_path / "lib", "run", [bank.policy(i) for i in range(len(bank))], rows, states, git_commit="x")
    lib = PolicyLibrary.load(tmp_path / "lib")
    assert lib.bank.clipped.tolist() == bank.clipped.tolist()
    np.testing.assert_allclose(lib.bank.deterministic_action(OBS), bank.deterministic_action(OBS))
    # a sigmoid policy digests as the same weights without the flag; the flag changes a clipped one's digest
    sig = bank.subset([0, 2])
    save_run(tmp_path / "sig", "run", [sig.policy(i) for i in range(2)], rows[:2], states[:2], git_commit="x")
    plain = PolicyLibrary.load(tmp_path / "sig")
    assert plain.policy_digests == (lib.policy_digests[0], lib.policy_digests[2])
    flipped = bank.subset([1])
    flipped.clipped[:] = False
    save_run(tmp_path / "flip", "run", [flipped.policy(0)], rows[:1], states[:1], git_commit="x")
    assert PolicyLibrary.load(tmp_path / "flip").policy_digests[0] != lib.policy_digests[1]


def test_ppo_with_the_clip_map_acts_on_the_bounds_and_exports_the_flag():
    agent = BatchedPPO(3, PPOConfig(action_map="clip", n_steps=8, batch_size=4, n_epochs=1, log_std_init=-0.5))
    with torch.no_grad():
        agent.params["actor_b3"].fill_(float(to_pre_action(ACTION_LOW, True)))  # mean at the bound
    agent._refresh_inference()
    obs = OBS[:3].astype(float)
    det = agent.predict(obs, deterministic=True)
    assert np.all((det >= ACTION_LOW) & (det <= ACTION_HIGH))
    sampled = np.concatenate([agent.predict(obs, deterministic=False) for _ in range(50)])
    assert (sampled == ACTION_LOW).mean() > 0.2  # the clipped Gaussian's mass on the bound
    assert agent.export_bank().clipped.tolist() == [True, True, True]
    with pytest.raises(ValueError, match="action_map"):
        PPOConfig(action_map="tanh")


def test_an_initial_action_on_the_bound_needs_the_clip_map():
    assert TrainConfig(action_map="clip", init_actions=(0.1, 0.3)).init_actions == (0.1, 0.3)
    with pytest.raises(ValueError, match="strictly between"):
        TrainConfig(init_actions=(0.1, 0.3))
    with pytest.raises(ValueError, match="action_map"):
        TrainConfig(action_map="box")


def test_the_onnx_export_of_a_clipped_policy_matches_it():
    from bsel.selection.export import _max_onnx_error, policy_to_onnx

    pol = _policy(5, True, -1.1)
    assert (pol.act(OBS) == np.float32(ACTION_LOW)).any()
    assert _max_onnx_error(policy_to_onnx(pol), pol) <= 1e-5


def test_diversity_under_the_clip_map_is_not_gained_by_moving_past_a_bound():
    """For a clipped policy a sample past a bound is the bound: its probability is the Gaussian's mass there, so a
    mean moved further past the bound (no action changes) gains no diversity, while the density would."""
    from scipy.stats import norm

    from bsel.policies.network import gaussian_log_prob, pre_action_log_prob

    x = torch.tensor([[-1.5, -1.0, 0.0, 1.2]])
    mean, log_std = torch.tensor([[-2.0, -2.0, -2.0, 0.5]]), torch.tensor([[-0.5]])
    got = pre_action_log_prob(x, mean, log_std, True)[0].numpy()
    sd = math.exp(-0.5)
    want = [norm.logcdf((-1 + 2) / sd), norm.logcdf((-1 + 2) / sd), float(gaussian_log_prob(x, mean, log_std)[0, 2])]
    np.testing.assert_allclose(got[:3], want, rtol=1e-5)
    assert got[3] == pytest.approx(norm.logcdf((0.5 - 1) / sd), rel=1e-5)
    assert torch.equal(pre_action_log_prob(x, mean, log_std, False), gaussian_log_prob(x, mean, log_std))

    z = 2
    ref = BatchedPPO(z, PPOConfig(action_map="clip", seed=5)).export_bank()
    cfg = PPOConfig(action_map="clip", seed=2, diversity_weight=1.0)
    ppo = BatchedPPO(z, cfg)
    ppo.set_diversity_references([ref.subset([i]) for i in range(z)])
    obs = torch.zeros(z, 16, 6)
    with torch.no_grad():  # the reference's mean deep past the lower bound: it always acts 0.1
        ref.tensors["actor_b3"].fill_(-6.0)
    xs = torch.full((z, 16), -3.0)  # samples past the bound
    ref_logp = ref.log_prob_pre_action(obs, xs)
    mean = torch.full((z, 16), -8.0, requires_grad=True)  # further past it: the same actions
    d = ppo.diversity_term(xs, mean, ppo.params["log_std"], ref_logp, torch.ones(z, 16))
    np.testing.assert_allclose(d.detach().numpy(), 1.0, atol=1e-4)  # ratio 1: no diversity
    d.sum().backward()
    assert mean.grad.abs().max() < 1e-3


def test_a_start_past_the_bound_acts_on_the_bound_and_explores_the_box_less():
    """start_at with a margin: a clip zone started on a bound puts its mean that many initial standard deviations past
    it, so every deterministic action is the bound and sampled actions leave it with probability Phi(-margin)."""
    obs = OBS[:20].astype(float)
    for margin, inside in ((0.0, 0.5), (1.0, 0.159), (2.0, 0.023)):
        agent = BatchedPPO(4, PPOConfig(action_map="clip", log_std_init=-1.0, seed=3))
        agent.start_at(ACTION_LOW, margin)
        expected = -1.0 - margin * math.exp(-1.0)
        np.testing.assert_allclose(agent.params["actor_b3"].detach().numpy().ravel(), expected, atol=1e-6)
        det = np.stack([agent.predict(o[None].repeat(4, 0)) for o in obs])
        if margin:
            assert (det == ACTION_LOW).all()  # on the bound in every state
        sampled = np.stack([agent.predict(o[None].repeat(4, 0), deterministic=False) for o in obs for _ in range(50)])
        assert abs((sampled > ACTION_LOW).mean() - inside) < 0.04
    upper = BatchedPPO(2, PPOConfig(action_map="clip", log_std_init=-1.0))
    upper.start_at(ACTION_HIGH, 1.0)  # the upper bound: past it upwards
    np.testing.assert_allclose(upper.params["actor_b3"].detach().numpy().ravel(), 1.0 + math.exp(-1.0), atol=1e-6)
    inner = BatchedPPO(2, PPOConfig(action_map="clip", log_std_init=-1.0))
    inner.start_at(0.3, 2.0)  # inside the box the margin does nothing
    np.testing.assert_allclose(inner.predict(obs[:2]), 0.3, atol=0.02)
    sig = BatchedPPO(2, PPOConfig(action_map="sigmoid"))
    sig.start_at(0.3, 2.0)  # no bound to sit on
    np.testing.assert_allclose(sig.predict(obs[:2]), 0.3, atol=0.02)
    with pytest.raises(ValueError, match="margin must be a finite number >= 0"):
        agent.start_at(ACTION_LOW, -1.0)


def test_continuing_and_cloning_keep_each_zones_action_map():
    """Fine-tuning starts PPO from library policies: the agent takes each policy's map (here mixed), acts by it,
    exports it; cloning to logged actions fits through each zone's map."""
    from bsel.policies.cloning import LoggedSteps, clone_zone_policies

    bank = _mixed_bank().subset([0, 1, 3])  # sigmoid, clip, clip
    agent = BatchedPPO(3, PPOConfig(n_steps=8, batch_size=4, n_epochs=1))
    agent.load_policies(bank, steps_seen=100)
    assert agent.clipped.tolist() == [False, True, True]
    obs = np.repeat(OBS[None, :3], 3, axis=0)[0].astype(float)
    np.testing.assert_allclose(agent.predict(obs), bank.row_actor()(obs), atol=1e-5)
    assert agent.export_bank().clipped.tolist() == [False, True, True]
    for action_map in ("clip", "sigmoid"):  # fresh agents start where they are told, by their map
        fresh = BatchedPPO(3, PPOConfig(action_map=action_map))
        fresh.start_at(0.1 if action_map == "clip" else 0.3)
        start = fresh.predict(obs)
        target = 0.1 if action_map == "clip" else 0.3
        np.testing.assert_allclose(start, target, atol=0.02)  # the output weights are small, not zero
        if action_map == "clip":
            assert (start == ACTION_LOW).any()  # where the state's term is negative: on the bound itself
    t = 30
    states = np.repeat(OBS[:t, None, :], 3, axis=1).astype(float)
    targets = np.tile(np.array([0.1, 0.1, 0.6]), (t, 1))
    logs = LoggedSteps(("0", "1", "2"), states, targets, np.ones((t, 3), bool))
    fit = clone_zone_policies(agent, logs, epochs=300)
    # the clipped zone fits the bound exactly, the sigmoid zone only approaches it
    zone_mae = fit.zone_mae
    assert zone_mae["1"] < 1e-6 < zone_mae["0"] < 0.05 and zone_mae["2"] < 0.05
