"""One PPO agent for all zones of a building (the SARL baseline and its cloned warm start, WS-SA).

Where :class:`~bsel.policies.ppo.BatchedPPO` trains one small agent per zone on that zone's reward, the joint
agent sees every controlled zone's state at once (observation ``[Z * 6]``, the zones' states in zone order) and
sets every zone's minimum fraction at once (action ``[Z]``), rewarded with the building's objective (the mean of
the zones' step rewards, which share the building's energy between them, so that the reward's scale matches the
per-zone agents').

The learner is stable-baselines3's own PPO (``MlpPolicy``, two hidden layers of 64 with tanh for actor and critic,
state-independent log-std, SB3's rollout buffer, GAE and update), driven step by step from the runner's callback
instead of through a gymnasium loop: the runner owns the EnergyPlus state, so the agent is told each step's
states and, one step later, its reward. Observations are normalised like SB3's ``VecNormalize`` (running mean and
variance, clipped at 10). Actions are squashed into [0.1, 1] by :func:`bsel.spaces.squash` (the per-zone agents'
squashing); SB3's Gaussian works on the pre-squash value, so its log-probabilities and ratios are those of PPO on
the squashed action (the Jacobian cancels in the ratio).

Checkpoints are safetensors (policy weights and observation statistics), never pickles.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd

from bsel.objective import Objective, get_objective
from bsel.policies.network import HIDDEN, OBS_CLIP, OBS_EPS
from bsel.policies.train import last_step_rewards
from bsel.spaces import STATE_DIM, squash, unsquash

__all__ = ["JointAgent", "JointTrainingController", "joint_predictor", "sb3_ppo"]


#: Bound of the pre-squash action (SB3 needs a finite box; the squashed action is within 1e-8 of its limits here).
PRE_SQUASH_BOUND = 20.0


class _Spaces(gym.Env):
    """The joint agent's spaces, for building the SB3 model; never stepped (the runner drives the agent)."""

    def __init__(self, n_obs: int, n_actions: int):
        self.observation_space = gym.spaces.Box(-OBS_CLIP, OBS_CLIP, shape=(n_obs,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-PRE_SQUASH_BOUND, PRE_SQUASH_BOUND, shape=(n_actions,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):  # pragma: no cover - SB3 never resets it here
        raise RuntimeError("the joint agent is driven by the runner, not through gymnasium")

    def step(self, action):  # pragma: no cover
        raise RuntimeError("the joint agent is driven by the runner, not through gymnasium")


def sb3_ppo(env, settings: dict, *, seed: int):
    """stable-baselines3's ``PPO("MlpPolicy")`` with bsel's network (tanh MLPs of 64 x 64 for actor and critic, a
    state-independent log-std) and PPO settings (``learning_rate, n_steps, batch_size, n_epochs, gamma,
    log_std_init``, :func:`bsel.policies.train.ppo_settings`); the rest are SB3's defaults, which are
    :class:`bsel.policies.ppo.PPOConfig`'s (GAE lambda 0.95, clip 0.2, no entropy bonus, value weight 0.5,
    gradient norm 0.5)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    model = PPO(
        "MlpPolicy",
        env,
        learning_rate=settings["learning_rate"],
        n_steps=settings["n_steps"],
        batch_size=settings["batch_size"],
        n_epochs=settings["n_epochs"],
        gamma=settings["gamma"],
        seed=seed,
        device="cpu",
        policy_kwargs={
            "net_arch": {"pi": [HIDDEN, HIDDEN], "vf": [HIDDEN, HIDDEN]},
            "activation_fn": torch.nn.Tanh,
            "log_std_init": settings["log_std_init"],
        },
        verbose=0,
    )
    # SB3's default logger makes a log folder in the system's temporary directory on every learn(); log nowhere
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


class JointAgent:
    """SB3 PPO over the joint observation of ``zones`` (see the module docstring).

    Parameters
    ----------
    zones : the controlled zones, in the order of the observation blocks and actions.
    settings : PPO settings (``learning_rate, n_steps, batch_size, n_epochs, gamma, log_std_init``, as
        :func:`bsel.policies.train.ppo_settings` gives them).
    seed : seeds SB3 (weights and sampling).
    init_action : initial deterministic action of every zone (the output layer's bias), fraction.
    reward_scale : factor applied to rewards before they reach PPO.
    """

    def __init__(
        self,
        zones: Sequence[str],
        settings: dict,
        *,
        seed: int = 0,
        init_action: float = 0.3,
        reward_scale: float = 1.0,
    ):
        import torch

        self.zones = tuple(zones)
        z = len(self.zones)
        self.model = sb3_ppo(_Spaces(z * STATE_DIM, z), settings, seed=seed)
        with torch.no_grad():
            self.model.policy.action_net.bias.fill_(float(unsquash(init_action)))
        self.reward_scale = float(reward_scale)
        self.obs_mean = np.zeros(z * STATE_DIM)
        self.obs_var = np.ones(z * STATE_DIM)
        self.obs_count = 1e-4
        self._pending = None
        self._episode_start = True
        self._episode_return = 0.0
        self.episode_returns: list[float] = []

    # -- observation statistics ----------------------------------------------------------------------------
    def set_obs_stats(self, mean: np.ndarray, var: np.ndarray, count: float) -> None:
        self.obs_mean, self.obs_var, self.obs_count = np.asarray(mean, float), np.asarray(var, float), float(count)

    def _update_stats(self, obs: np.ndarray) -> None:
        """SB3 ``RunningMeanStd.update`` with one sample."""
        delta = obs - self.obs_mean
        total = self.obs_count + 1
        self.obs_mean = self.obs_mean + delta / total
        self.obs_var = (self.obs_var * self.obs_count + delta**2 * self.obs_count / total) / total
        self.obs_count = total

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """``clip((obs - mean) / sqrt(var + 1e-8), -10, 10)`` as float32 (any leading shape, last axis Z*6)."""
        z = (np.asarray(obs, float) - self.obs_mean) / np.sqrt(self.obs_var + OBS_EPS)
        return np.clip(z, -OBS_CLIP, OBS_CLIP).astype(np.float32)

    # -- acting ----------------------------------------------------------------------------------------------
    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Actions ``[Z]`` in [0.1, 1] for the joint observation ``[Z * 6]`` (nothing stored)."""
        import torch

        with torch.no_grad():
            x, _ = self.model.policy.predict(self.normalize(obs)[None], deterministic=deterministic)
        return squash(np.asarray(x, dtype=np.float64)[0])

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Sample actions ``[Z]`` for ``obs [Z * 6]`` and keep the transition's first half; updates first when
        the rollout buffer is full (bootstrapping from ``obs``)."""
        import torch

        if self._pending is not None:
            raise RuntimeError("act() called twice without observe() in between")
        obs = np.asarray(obs, dtype=np.float64)
        self._update_stats(obs)
        obs_t = torch.as_tensor(self.normalize(obs)[None])
        buffer = self.model.rollout_buffer
        if buffer.full:
            with torch.no_grad():
                last_values = self.model.policy.predict_values(obs_t)
            self._update(last_values, done=False)
        with torch.no_grad():
            x, value, log_prob = self.model.policy(obs_t)
        self._pending = (obs_t.numpy(), x.numpy(), value, log_prob)
        return squash(np.clip(x.numpy()[0].astype(np.float64), -PRE_SQUASH_BOUND, PRE_SQUASH_BOUND))

    def observe(self, reward: float, done: bool) -> None:
        """The reward of the last action; ``done`` ends the episode (terminal, no bootstrap)."""
        import torch

        if self._pending is None:
            raise RuntimeError("observe() called without a preceding act()")
        if not np.isfinite(reward):
            raise ValueError("the reward is not finite")
        obs, x, value, log_prob = self._pending
        self._pending = None
        buffer = self.model.rollout_buffer
        buffer.add(obs, x, np.array([reward * self.reward_scale]), np.array([self._episode_start]), value, log_prob)
        self.model.num_timesteps += 1
        self._episode_start = bool(done)
        self._episode_return += reward
        if done:
            self.episode_returns.append(self._episode_return)
            self._episode_return = 0.0
            if buffer.full:
                self._update(torch.zeros(1, 1), done=True)

    def _update(self, last_values, done: bool) -> None:
        buffer = self.model.rollout_buffer
        buffer.compute_returns_and_advantage(last_values=last_values, dones=np.array([done]))
        self.model.train()
        buffer.reset()

    # -- checkpoints ---------------------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Policy weights and observation statistics as safetensors (the optimiser starts afresh on load)."""
        import torch
        from safetensors.torch import save_file

        tensors = {f"policy.{k}": v.detach().clone().contiguous() for k, v in self.model.policy.state_dict().items()}
        tensors["obs_mean"] = torch.as_tensor(self.obs_mean)
        tensors["obs_var"] = torch.as_tensor(self.obs_var)
        tensors["obs_count"] = torch.as_tensor([self.obs_count])
        save_file(tensors, str(path), metadata={"zones": ",".join(self.zones), "format": "bsel-joint/1"})

    def load(self, path: str | Path) -> None:
        from safetensors import safe_open
        from safetensors.torch import load_file

        with safe_open(str(path), framework="pt") as f:
            zones = tuple((f.metadata() or {}).get("zones", "").split(","))
        if zones != self.zones:
            raise ValueError(f"{path}: the checkpoint's zones {zones} are not the agent's {self.zones}")
        tensors = load_file(str(path))
        state = {k[len("policy.") :]: v for k, v in tensors.items() if k.startswith("policy.")}
        self.model.policy.load_state_dict(state)
        self.set_obs_stats(
            tensors["obs_mean"].double().numpy(), tensors["obs_var"].double().numpy(), float(tensors["obs_count"][0])
        )


class JointTrainingController:
    """Drives a :class:`JointAgent` from the runner: the controlled zones get the agent's actions, the others the
    default controller; the reward of step k (the mean of the controlled zones' step rewards under the objective)
    arrives at step k+1."""

    def __init__(self, agent: JointAgent, objective: str | Objective, controlled: np.ndarray):
        self.agent = agent
        self.objective = get_objective(objective)
        self.controlled = np.asarray(controlled, dtype=bool)
        #: the runner computes the zones' energy shares per step only for whole-building objectives
        self.needs_zone_energy = not self.objective.is_thesis

    def __call__(self, states: np.ndarray, info) -> np.ndarray:
        if info.step > 0:
            rewards = self.objective.step_rewards_from_info(info)
            self.agent.observe(float(rewards[self.controlled].mean()), done=False)
        actions = np.asarray(info.default_action, dtype=float).copy()
        actions[self.controlled] = self.agent.act(states[self.controlled].reshape(-1))
        return actions

    def finish(self, records: pd.DataFrame, zones: Sequence[str]) -> None:
        """Deliver the last step's reward (read from the run's records) and end the episode."""
        rewards = last_step_rewards(self.objective, records, zones)
        self.agent.observe(float(rewards[self.controlled].mean()), done=True)


def joint_predictor(agent: JointAgent, controlled: np.ndarray):
    """A ``predict(states [Z, 6]) -> [Z]`` over all zones from the joint agent (uncontrolled zones get NaN,
    which the caller replaces by the default controller)."""
    controlled = np.asarray(controlled, dtype=bool)

    def predict(states: np.ndarray, deterministic: bool = True) -> np.ndarray:
        out = np.full(len(controlled), np.nan)
        out[controlled] = agent.predict(np.asarray(states)[controlled].reshape(-1), deterministic=deterministic)
        return out

    return predict
