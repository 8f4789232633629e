"""Batched, independent PPO for the Z zones of one building, with the diversity term of METHOD.md 2.

Each zone has its own actor-critic (a :class:`~bsel.policies.network.ZonePolicy`), its own rollout buffer,
advantage normalisation, observation statistics and gradient-norm clipping; the Z networks are only *stored*
together (stacked weights ``[Z, ...]``) so that one batched forward/backward trains them all. The zone losses
are summed, every zone's loss depends only on its own slice of the stacked parameters, Adam is elementwise,
and gradient clipping is per zone, so training Z zones together gives the same result as Z separate runs
fed the same data and minibatch order (checked in ``tests/policies/test_ppo.py``).

The trainer is driven step by step from a simulation callback::

    ppo = BatchedPPO(n_zones=15, config=PPOConfig(seed=0))
    for each 15-minute step:
        actions = ppo.act(obs)            # obs [Z, 6] -> actions [Z] in [0.1, 1], sampled
        ...simulate the step...
        ppo.observe(rewards, done)        # rewards [Z] of those actions; done at the episode's end
    policies = ppo.export_policies()      # frozen observation statistics inside

``update()`` runs by itself once ``n_steps`` transitions are collected.

Borrowed from stable-baselines3 (SB3) PPO, with the same semantics: GAE(lambda) returns and advantages
(``RolloutBuffer.compute_returns_and_advantage``; SB3's buffer flattens environments into one batch, which
would mix zones, so a zone-batched buffer of our own is used), the clipped surrogate, unclipped MSE value loss,
per-minibatch advantage normalisation, ``approx_kl = mean((r - 1) - log r)``, Adam with ``eps=1e-5``, gradient
clipping ``max_norm / (norm + 1e-6)``, the orthogonal initialisation, observation normalisation with
:class:`~stable_baselines3.common.running_mean_std.RunningMeanStd` updated on every collected observation and
:func:`~stable_baselines3.common.utils.explained_variance`.

Actions are stored as pre-squash samples ``x``; ratios between the current and the old policy, and between
the policy and a diversity reference, are taken in ``x`` space, where they equal the ratios of the squashed
densities because the Jacobian of the squashing is the same for both and cancels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.utils import explained_variance

from bsel.policies.bank import ACTOR_KEYS, CRITIC_KEYS, STACKED_KEYS, PolicyBank
from bsel.policies.network import (
    OBS_CLIP,
    OBS_EPS,
    ZonePolicy,
    gaussian_log_prob,
    pre_action_log_prob,
    rows_mlp,
    stacked_mlp,
)
from bsel.spaces import ACTION_HIGH, ACTION_LOW, ACTION_MAPS, STATE_DIM, to_action, to_pre_action

__all__ = ["BatchedPPO", "PPOConfig"]

_HALF_LOG_2PI_E = 0.5 * math.log(2.0 * math.pi * math.e)


@dataclass(frozen=True)
class PPOConfig:
    """Hyperparameters of :class:`BatchedPPO` (SB3 PPO defaults except where noted)."""

    learning_rate: float = 3e-4
    """Adam step size."""
    n_steps: int = 1024
    """Transitions collected per zone between two updates."""
    batch_size: int = 256
    """Minibatch size per zone (each zone's minibatch comes from its own buffer)."""
    n_epochs: int = 10
    """Passes over the rollout per update."""
    gamma: float = 0.99
    """Discount for GAE and the value targets. The episode objective of METHOD.md 1 is undiscounted (one month,
    discount 1); a discount below 1 is kept here as a variance-reducing training hyperparameter."""
    gae_lambda: float = 0.95
    """GAE(lambda) trade-off between bias and variance of the advantages."""
    clip_range: float = 0.2
    """PPO ratio clipping epsilon."""
    ent_coef: float = 0.0
    """Weight of the entropy bonus (entropy of the pre-squash Gaussian)."""
    vf_coef: float = 0.5
    """Weight of the value loss."""
    max_grad_norm: float = 0.5
    """Gradient-norm clipping, applied to each zone's gradient separately (keeps zones independent)."""
    diversity_weight: float = 0.0
    """w of METHOD.md 2: loss = L_PPO - w * D; 0 switches the diversity term off."""
    rho_max: float = 10.0
    """Cap of the symmetric density ratio ``max(pi/p', p'/pi)`` in the diversity term."""
    diversity_eps: float = 1e-3
    """eps in the denominator ``|G(s) - V_p'(s)| + eps`` of the diversity term."""
    diversity_through_std: bool = False
    """Whether the diversity term may also act on the log-std. False (default): the log-std is detached inside
    D, so D can only move the action mean. With True, the cheapest way to raise the density ratio is to narrow
    the Gaussian, which changes no deterministic action: in the first library (25 episodes) the std fell from
    0.44 (w = 0) to 0.10 (w = 10) and the spread of deterministic actions was lower at w = 10 than at w = 1."""
    normalize_advantage: bool = True
    """Normalise advantages to zero mean, unit variance per zone and minibatch."""
    normalize_obs: bool = True
    """Running observation normalisation per zone (SB3 VecNormalize); False keeps mean 0, variance 1."""
    reward_scale: float = 1.0
    """Rewards are multiplied by this before learning (value targets and the diversity G are in scaled
    units; references should be trained with the same scale). Episode returns in ``history`` are unscaled."""
    log_std_init: float = 0.0
    """Initial log standard deviation of the pre-squash Gaussian."""
    action_map: str = "sigmoid"
    """How the Gaussian's sample becomes the action (:data:`bsel.spaces.ACTION_MAPS`): ``sigmoid`` squashing (the
    thesis's) or ``clip``, stable-baselines3's Gaussian on the box rescaled to [-1, 1] with clipping (there a log-std
    of -0.5 explores about +-0.27 of the fraction, and a mean past a bound sits on it)."""
    n_visited_states: int = 1000
    """Size of the per-zone uniform (reservoir) sample of visited states kept for the library."""
    seed: int = 0
    """Seeds initial weights, action noise, minibatch order and the state sample: same seed, same weights."""

    def __post_init__(self):
        checks = {
            "learning_rate": self.learning_rate > 0,
            "n_steps": self.n_steps >= 1,
            "batch_size": 1 <= self.batch_size,
            "n_epochs": self.n_epochs >= 1,
            "gamma": 0.0 <= self.gamma <= 1.0,
            "gae_lambda": 0.0 <= self.gae_lambda <= 1.0,
            "clip_range": self.clip_range > 0,
            "max_grad_norm": self.max_grad_norm > 0,
            "diversity_weight": self.diversity_weight >= 0,
            "rho_max": self.rho_max >= 1.0,
            "diversity_eps": self.diversity_eps > 0,
            "reward_scale": self.reward_scale > 0,
            "n_visited_states": self.n_visited_states >= 0,
            "action_map": self.action_map in ACTION_MAPS,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"invalid PPOConfig values: {', '.join(f'{k}={getattr(self, k)!r}' for k in bad)}")


class BatchedPPO:
    """Independent PPO for ``n_zones`` zones trained together (see the module docstring).

    Parameters
    ----------
    n_zones : int
        Z, number of zones (agents).
    config : PPOConfig
    zone_names : sequence of str, optional
        Names used as ids of the exported bank.

    Attributes
    ----------
    params : dict of torch.nn.Parameter
        Stacked weights, keys of :data:`bsel.policies.bank.STACKED_KEYS` minus the observation statistics.
    obs_rms : RunningMeanStd
        Per-zone observation statistics, ``mean``/``var`` of shape ``[Z, 6]``.
    num_timesteps : int
        Transitions collected per zone so far.
    n_updates : int
    episode_returns : list of ndarray ``[Z]``
        Unscaled return of every completed episode, in order.
    history : list of dict
        One record per update: ``update, timesteps, episodes`` and per zone (lists of length Z)
        ``policy_loss, value_loss, entropy, diversity, approx_kl, clip_fraction, explained_variance,
        mean_episode_return`` (mean over the episodes completed since the previous update; NaN if none).
    """

    def __init__(self, n_zones: int, config: PPOConfig | None = None, zone_names: Sequence[str] | None = None):
        if n_zones < 1:
            raise ValueError("n_zones must be >= 1")
        self.config = cfg = config if config is not None else PPOConfig()
        self.n_zones = z = int(n_zones)
        self.zone_names = [str(i) for i in range(z)] if zone_names is None else [str(n) for n in zone_names]
        if len(self.zone_names) != z:
            raise ValueError(f"{len(self.zone_names)} zone names for {z} zones")

        init = torch.Generator().manual_seed(cfg.seed)
        bank = PolicyBank.from_policies([ZonePolicy(log_std_init=cfg.log_std_init, generator=init) for _ in range(z)])
        #: ``[Z]`` bool: each zone's action map is ``clip`` (:attr:`PPOConfig.action_map`, or the loaded policies')
        self.clipped = np.full(z, cfg.action_map == "clip")
        self.params: dict[str, torch.nn.Parameter] = {
            k: torch.nn.Parameter(bank.tensors[k].clone()) for k in ACTOR_KEYS + CRITIC_KEYS + ("log_std",)
        }
        self.optimizer = torch.optim.Adam(self.params.values(), lr=cfg.learning_rate, eps=1e-5)
        self._torch_gen = torch.Generator().manual_seed(cfg.seed + 1)
        self._rng = np.random.default_rng([cfg.seed, 2])
        self._res_rng = np.random.default_rng([cfg.seed, 3])
        self.obs_rms = RunningMeanStd(shape=(z, STATE_DIM))

        n = cfg.n_steps
        self._obs_raw = np.zeros((z, n, STATE_DIM), np.float32)
        self._obs_norm = np.zeros((z, n, STATE_DIM), np.float32)
        self._x = np.zeros((z, n), np.float32)
        self._logp = np.zeros((z, n), np.float32)
        self._values = np.zeros((z, n), np.float32)
        self._rewards = np.zeros((z, n), np.float32)
        self._dones = np.zeros(n, bool)
        self._pos = 0
        self._awaiting_reward = False
        self._ep_return = np.zeros(z)
        self._ep_since_update: list[np.ndarray] = []
        self.episode_returns: list[np.ndarray] = []
        self.num_timesteps = 0
        self.n_updates = 0
        self.history: list[dict[str, Any]] = []
        self._reservoir = np.zeros((z, cfg.n_visited_states, STATE_DIM), np.float32)
        self._n_seen = 0
        self._res_u = np.zeros(4096)
        self._refs: PolicyBank | None = None
        self._ref_zone: torch.Tensor | None = None
        self._ref_count = torch.zeros(z)
        self._refresh_inference()

    # -- diversity references ----------------------------------------------------------------------------
    def set_diversity_references(self, per_zone: Sequence[PolicyBank | None]) -> None:
        """Set, per zone, the already learned policies to push away from (METHOD.md 2).

        ``per_zone[z]`` is a :class:`PolicyBank` (e.g. the w = 0 policy of the same zone, variant and seed)
        or None. The references are evaluated on the raw observations with their own normalisation and critic.
        """
        if len(per_zone) != self.n_zones:
            raise ValueError(f"{len(per_zone)} reference entries for {self.n_zones} zones")
        banks, zone_of = [], []
        for zi, b in enumerate(per_zone):
            if b is not None and len(b) > 0:
                banks.append(b)
                zone_of += [zi] * len(b)
        if not banks:
            self._refs, self._ref_zone, self._ref_count = None, None, torch.zeros(self.n_zones)
            return
        self._refs = PolicyBank.concat(banks).detach_()
        self._ref_zone = torch.as_tensor(zone_of, dtype=torch.long)
        self._ref_count = torch.bincount(self._ref_zone, minlength=self.n_zones).float()

    # -- networks ----------------------------------------------------------------------------------------
    def _layers(self, net: str) -> list[tuple[torch.Tensor, torch.Tensor]]:
        p = self.params
        return [(p[f"{net}_w{i}"], p[f"{net}_b{i}"]) for i in (1, 2, 3)]

    def _normalize_np(self, obs: np.ndarray) -> np.ndarray:
        if not self.config.normalize_obs:
            return obs.astype(np.float32)
        z = (obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + OBS_EPS)
        return np.clip(z, -OBS_CLIP, OBS_CLIP).astype(np.float32)

    def _check_obs(self, obs) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        if obs.shape != (self.n_zones, STATE_DIM):
            raise ValueError(f"obs must be [{self.n_zones}, {STATE_DIM}], got {obs.shape}")
        if not np.all(np.isfinite(obs)):
            raise ValueError("obs contain non-finite values")
        return obs

    @torch.no_grad()
    def _refresh_inference(self) -> None:
        """Copy the weights to numpy for the per-step forward of :meth:`act`: actor and critic stacked along
        the batch axis (``[2Z, ...]``), three batched float32 matmuls (about 17 us for 15 zones, against
        about 135 us for the same forward in torch, whose per-call overhead dominates at this size)."""
        p = {k: v.detach() for k, v in self.params.items()}

        def stack(key: str, transpose: bool) -> np.ndarray:
            t = torch.cat([p[f"actor_{key}"], p[f"critic_{key}"]], 0)
            return np.ascontiguousarray((t.transpose(1, 2) if transpose else t.unsqueeze(1)).numpy())

        self._fused = tuple(stack(k, k.startswith("w")) for k in ("w1", "b1", "w2", "b2", "w3", "b3"))
        self._log_std_np = p["log_std"].numpy().copy()
        self._std_np = np.exp(self._log_std_np)
        # the zones' action maps for bsel.spaces: one bool when all zones share a map, else per zone
        same = bool((self.clipped == self.clipped[0]).all())
        self._action_flags = bool(self.clipped[0]) if same else self.clipped.copy()
        #: ``[Z, 1]`` bool tensor of the clip zones for the torch losses, or False when there is none
        self.zone_flags = torch.as_tensor(self.clipped).unsqueeze(1) if self.clipped.any() else False

    def _mean_value(self, obs_norm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Actor means ``[Z]`` (pre-squash) and critic values ``[Z]`` for normalised observations ``[Z, 6]``."""
        out = rows_mlp(np.concatenate([obs_norm, obs_norm]), *self._fused)  # actor rows, then critic rows
        z = self.n_zones
        return out[:z], out[z:]

    def predict(self, obs, deterministic: bool = True) -> np.ndarray:
        """Actions ``[Z]`` for ``obs [Z, 6]`` without storing anything or updating statistics."""
        obs = self._check_obs(obs)
        mean, _ = self._mean_value(self._normalize_np(obs))
        x = mean
        if not deterministic:
            x = mean + self._std_np * self._rng.standard_normal(self.n_zones)
        return to_action(x, self._action_flags)

    # -- collection --------------------------------------------------------------------------------------
    def act(self, obs) -> np.ndarray:
        """Sample actions ``[Z]`` in [0.1, 1] for ``obs [Z, 6]`` and store the transition's first half.

        Updates the observation statistics with ``obs``; if the buffer is full (the previous episode did not
        end), bootstraps from ``obs`` and runs :meth:`update` first. Must alternate with :meth:`observe`.
        """
        if self._awaiting_reward:
            raise RuntimeError("act() called twice without observe() in between")
        obs = self._check_obs(obs)
        if self.config.normalize_obs:  # == obs_rms.update(obs[None]) without the moments of one sample
            self.obs_rms.update_from_moments(obs, np.zeros_like(obs), 1)
        obs_norm = self._normalize_np(obs)
        if self._pos == self.config.n_steps:
            _, last_values = self._mean_value(obs_norm)
            self.update(last_values)
        mean, value = self._mean_value(obs_norm)
        log_std = self._log_std_np
        noise = self._rng.standard_normal(self.n_zones).astype(np.float32)
        x = mean + self._std_np * noise
        p = self._pos
        self._obs_raw[:, p] = obs
        self._obs_norm[:, p] = obs_norm
        self._x[:, p] = x
        self._logp[:, p] = -0.5 * noise * noise - log_std - 0.5 * math.log(2 * math.pi)
        self._values[:, p] = value
        self._sample_state(obs)
        self._awaiting_reward = True
        return to_action(x.astype(np.float64), self._action_flags)

    def _sample_state(self, obs: np.ndarray) -> None:
        k = self._reservoir.shape[1]
        t = self._n_seen
        if t < k:
            self._reservoir[:, t] = obs
        elif k > 0:
            i = t % len(self._res_u)
            if i == 0:
                self._res_rng.random(out=self._res_u)
            j = int(self._res_u[i] * (t + 1))
            if j < k:
                self._reservoir[:, j] = obs
        self._n_seen += 1

    def observe(self, rewards, done: bool) -> None:
        """Record the rewards ``[Z]`` of the last actions; ``done`` ends the episode (all zones at once).

        An episode end is treated as terminal (no bootstrap). Runs :meth:`update` when the buffer is full and
        the episode ended; otherwise the update waits for the next :meth:`act`, which supplies the bootstrap.
        """
        if not self._awaiting_reward:
            raise RuntimeError("observe() called without a preceding act()")
        r = np.asarray(rewards, dtype=np.float64).reshape(-1)
        if r.shape != (self.n_zones,):
            raise ValueError(f"rewards must be [{self.n_zones}], got {np.shape(rewards)}")
        if not np.all(np.isfinite(r)):
            raise ValueError("rewards contain non-finite values")
        p = self._pos
        self._rewards[:, p] = r * self.config.reward_scale
        self._dones[p] = bool(done)
        self._ep_return += r
        if done:
            self.episode_returns.append(self._ep_return.copy())
            self._ep_since_update.append(self._ep_return.copy())
            self._ep_return[:] = 0.0
        self._pos += 1
        self.num_timesteps += 1
        self._awaiting_reward = False
        if self._pos == self.config.n_steps and done:
            self.update(np.zeros(self.n_zones, np.float32))

    # -- learning ----------------------------------------------------------------------------------------
    def _gae(self, last_values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        n = self._pos
        adv = np.zeros((self.n_zones, n), np.float32)
        last = np.zeros(self.n_zones, np.float32)
        next_values = np.asarray(last_values, np.float32)
        for t in range(n - 1, -1, -1):
            nonterminal = 0.0 if self._dones[t] else 1.0
            nv = next_values if t == n - 1 else self._values[:, t + 1]
            delta = self._rewards[:, t] + cfg.gamma * nv * nonterminal - self._values[:, t]
            last = delta + cfg.gamma * cfg.gae_lambda * nonterminal * last
            adv[:, t] = last
        return adv, adv + self._values[:, :n]

    @torch.no_grad()
    def _diversity_constants(self, returns: torch.Tensor):
        """Reference log-densities ``[R, n]`` of the stored pre-actions and ``1 / (|G - V_p'| + eps)``."""
        refs, zone = self._refs, self._ref_zone
        n = returns.shape[1]
        obs = torch.from_numpy(self._obs_raw[:, :n])[zone]  # [R, n, 6]
        x = torch.from_numpy(self._x[:, :n])[zone]
        ref_logp = refs.log_prob_pre_action(obs, x)
        inv = 1.0 / ((returns[zone] - refs.value(obs)).abs() + self.config.diversity_eps)
        return ref_logp, inv

    def diversity_term(
        self,
        x: torch.Tensor,
        mean: torch.Tensor,
        log_std: torch.Tensor,
        ref_logp: torch.Tensor,
        inv_gap: torch.Tensor,
    ) -> torch.Tensor:
        """D of METHOD.md 2 per zone, ``[Z]``, for a minibatch of B stored pre-actions.

        ``d = min(max(pi/p', p'/pi), rho_max) / (|G - V_p'| + eps)`` for every reference p' of the zone, averaged
        over the minibatch and over the zone's references (0 for a zone without references).

        Parameters
        ----------
        x : ``[Z, B]`` pre-squash actions; mean : ``[Z, B]`` the actor's means at those states (with gradient);
        log_std : ``[Z]``; ref_logp : ``[R, B]`` references' log-densities of ``x``; inv_gap : ``[R, B]``
        ``1 / (|G - V_p'| + eps)``.
        """
        cfg = self.config
        zone = self._ref_zone
        std = log_std if cfg.diversity_through_std else log_std.detach()
        # the action's probability: for clip zones a sample past a bound counts as the bound (its mass)
        logp = pre_action_log_prob(x, mean, std.unsqueeze(1), self.zone_flags)
        gap = (logp[zone] - ref_logp).abs().clamp(max=math.log(cfg.rho_max))
        d_ref = (torch.exp(gap) * inv_gap).mean(1)  # [R]
        return torch.zeros(self.n_zones).index_add(0, zone, d_ref) / self._ref_count.clamp(min=1)

    def update(self, last_values: np.ndarray | None = None) -> dict[str, Any]:
        """One PPO update on the collected transitions (normally called automatically); returns its record.

        ``last_values [Z]``: critic values of the observation after the last stored one (0 if it ended an
        episode). With None, the buffer must end an episode.
        """
        cfg = self.config
        n, z = self._pos, self.n_zones
        if n == 0:
            raise RuntimeError("update() with an empty buffer")
        if last_values is None:
            if not self._dones[n - 1]:
                raise ValueError("last_values needed: the buffer does not end an episode")
            last_values = np.zeros(z, np.float32)
        adv_np, ret_np = self._gae(last_values)
        obs = torch.from_numpy(self._obs_norm[:, :n])
        x = torch.from_numpy(self._x[:, :n])
        old_logp = torch.from_numpy(self._logp[:, :n])
        adv = torch.from_numpy(adv_np)
        ret = torch.from_numpy(ret_np)
        w = cfg.diversity_weight
        use_div = w > 0 and self._refs is not None
        if use_div:
            ref_logp, inv = self._diversity_constants(ret)
        batch = min(cfg.batch_size, n)
        stats = {k: torch.zeros(z) for k in ("pl", "vl", "ent", "div", "kl", "clip")}
        n_mb = 0
        for _ in range(cfg.n_epochs):
            perm = torch.randperm(n, generator=self._torch_gen)
            for lo in range(0, n, batch):
                idx = perm[lo : lo + batch]
                if len(idx) < 2 and n > 1:
                    continue
                ob, xb, adv_b = obs[:, idx], x[:, idx], adv[:, idx]
                if cfg.normalize_advantage and len(idx) > 1:
                    adv_b = (adv_b - adv_b.mean(1, keepdim=True)) / (adv_b.std(1, keepdim=True) + 1e-8)
                log_std = self.params["log_std"]
                mean = stacked_mlp(ob, self._layers("actor")).squeeze(-1)
                logp = gaussian_log_prob(xb, mean, log_std.unsqueeze(1))
                log_ratio = logp - old_logp[:, idx]
                ratio = torch.exp(log_ratio)
                surr = torch.min(ratio * adv_b, ratio.clamp(1 - cfg.clip_range, 1 + cfg.clip_range) * adv_b)
                policy_loss = -surr.mean(1)
                value = stacked_mlp(ob, self._layers("critic")).squeeze(-1)
                value_loss = ((ret[:, idx] - value) ** 2).mean(1)
                entropy = log_std + _HALF_LOG_2PI_E
                loss = policy_loss + cfg.vf_coef * value_loss - cfg.ent_coef * entropy
                if use_div:
                    div = self.diversity_term(xb, mean, log_std, ref_logp[:, idx], inv[:, idx])
                    loss = loss - w * div
                else:
                    div = torch.zeros(z)
                self.optimizer.zero_grad(set_to_none=False)
                loss.sum().backward()
                self._clip_grad_per_zone()
                self.optimizer.step()
                with torch.no_grad():
                    stats["pl"] += policy_loss
                    stats["vl"] += value_loss
                    stats["ent"] += entropy
                    stats["div"] += div
                    stats["kl"] += ((ratio - 1) - log_ratio).mean(1)
                    stats["clip"] += ((ratio - 1).abs() > cfg.clip_range).float().mean(1)
                n_mb += 1
        n_mb = max(n_mb, 1)
        self.n_updates += 1
        self._refresh_inference()
        ep_mean = np.mean(self._ep_since_update, axis=0) if self._ep_since_update else np.full(z, np.nan)
        ev = [float(explained_variance(self._values[i, :n], ret_np[i])) for i in range(z)]
        record = {
            "update": self.n_updates,
            "timesteps": self.num_timesteps,
            "episodes": len(self.episode_returns),
            "policy_loss": (stats["pl"] / n_mb).tolist(),
            "value_loss": (stats["vl"] / n_mb).tolist(),
            "entropy": (stats["ent"] / n_mb).tolist(),
            "diversity": (stats["div"] / n_mb).tolist(),
            "approx_kl": (stats["kl"] / n_mb).tolist(),
            "clip_fraction": (stats["clip"] / n_mb).tolist(),
            "explained_variance": ev,
            "mean_episode_return": ep_mean.tolist(),
            "std": np.exp(self.params["log_std"].detach().numpy()).tolist(),
        }
        self.history.append(record)
        self._ep_since_update = []
        self._pos = 0
        return record

    @torch.no_grad()
    def _clip_grad_per_zone(self) -> None:
        grads = [p.grad for p in self.params.values()]
        sq = torch.stack([g.reshape(self.n_zones, -1).pow(2).sum(1) for g in grads]).sum(0)
        coef = (self.config.max_grad_norm / (sq.sqrt() + 1e-6)).clamp(max=1.0)
        for g in grads:
            g.mul_(coef.view(-1, *([1] * (g.dim() - 1))))

    @torch.no_grad()
    def start_at(self, action: float, margin: float = 0.0) -> None:
        """Set every zone's initial mean action (a minimum fraction) through the actor's output bias, by each zone's
        action map (the output weights are near zero at initialisation, so the mean is about ``action`` in every
        state).

        ``margin`` (standard deviations of the initial Gaussian, >= 0) applies to ``clip`` zones started on a bound:
        their mean starts that far past the bound, so that the deterministic action is the bound in every state
        until learning moves the mean back across it, and the sampled actions fall inside the box with probability
        ``Phi(-margin)`` (50 % at 0, 16 % at 1, 2.3 % at 2). 0 puts the mean on the bound itself.
        """
        if not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin must be a finite number >= 0, got {margin!r}")
        pre = to_pre_action(np.full(self.n_zones, float(action)), self._action_flags)
        if margin:
            past = margin * math.exp(self.config.log_std_init)
            on_low = self.clipped & np.isclose(float(action), ACTION_LOW)
            on_high = self.clipped & np.isclose(float(action), ACTION_HIGH)
            pre = np.where(on_low, pre - past, np.where(on_high, pre + past, pre))
        pre = torch.as_tensor(pre)
        self.params["actor_b3"].copy_(pre.to(torch.float32).view_as(self.params["actor_b3"]))
        self._refresh_inference()

    # -- continuing a trained run -------------------------------------------------------------------------
    @torch.no_grad()
    def load_policies(self, bank: PolicyBank, steps_seen: int, visited_states: np.ndarray | None = None) -> None:
        """Start from already trained policies (one per zone, in zone order) to train them on.

        Copies the weights, log-std and action maps, takes the observation statistics as if ``steps_seen``
        observations had produced them, and refills the visited-state sample (``[Z, K, 6]``) so that the reservoir
        stays a uniform sample over all ``steps_seen`` + new steps. The optimizer starts afresh (Adam's moments are
        not stored with a policy), so a continued run is not bit-identical to one run of the total length.
        """
        if len(bank) != self.n_zones:
            raise ValueError(f"{len(bank)} policies for {self.n_zones} zones")
        if steps_seen < 1:
            raise ValueError("steps_seen must be >= 1")
        for key, param in self.params.items():
            src = bank.tensors[key]
            if src.shape != param.shape:
                raise ValueError(f"policy tensor {key} has shape {tuple(src.shape)}, expected {tuple(param.shape)}")
            param.copy_(src)
        self.clipped = bank.clipped.numpy().copy()
        self.obs_rms.mean = bank.tensors["obs_mean"].double().numpy().copy()
        self.obs_rms.var = bank.tensors["obs_var"].double().numpy().copy()
        self.obs_rms.count = float(steps_seen)
        if visited_states is not None and self._reservoir.shape[1] > 0:
            states = np.asarray(visited_states, np.float32)
            k = min(states.shape[1], self._reservoir.shape[1])
            if states.shape[0] != self.n_zones or states.shape[2] != STATE_DIM:
                raise ValueError(f"visited_states must be [{self.n_zones}, K, {STATE_DIM}], got {states.shape}")
            self._reservoir[:, :k] = states[:, :k]
            # a full sample stands for all steps seen; a partial one holds every step the run saw
            self._n_seen = int(steps_seen) if k == self._reservoir.shape[1] else k
        self._refresh_inference()

    # -- export ------------------------------------------------------------------------------------------
    def export_bank(self) -> PolicyBank:
        """The current policies as a :class:`PolicyBank` (ids = zone names), statistics frozen."""
        tensors = {k: v.detach().clone() for k, v in self.params.items()}
        tensors["obs_mean"] = torch.as_tensor(self.obs_rms.mean, dtype=torch.float32).clone()
        tensors["obs_var"] = torch.as_tensor(self.obs_rms.var, dtype=torch.float32).clone()
        if not self.config.normalize_obs:
            tensors["obs_mean"].zero_()
            tensors["obs_var"].fill_(1.0)
        return PolicyBank({k: tensors[k] for k in STACKED_KEYS}, self.zone_names, self.clipped.copy())

    def export_policies(self) -> list[ZonePolicy]:
        """One :class:`ZonePolicy` per zone with the observation statistics frozen at this moment."""
        bank = self.export_bank()
        return [bank.policy(i) for i in range(self.n_zones)]

    def visited_states(self) -> np.ndarray:
        """Uniform sample ``[Z, K, 6]`` of the raw states visited so far, ``K = min(n_visited_states, steps)``."""
        return self._reservoir[:, : min(self._n_seen, self._reservoir.shape[1])].copy()

    def config_dict(self) -> dict[str, Any]:
        """The configuration as a plain dict (for ``library.json``)."""
        return asdict(self.config)
