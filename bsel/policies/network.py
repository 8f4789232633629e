"""One zone's actor-critic network (METHOD.md 2) and the stacked-MLP math shared with batched PPO.

A policy maps the zone state (``bsel.spaces.STATE_NAMES`` order, shape ``(6,)``) to a Gaussian over the
pre-squash action ``x`` with a state-independent standard deviation; the action is ``bsel.spaces.to_action(x,
clipped)`` in [0.1, 1], by the policy's action map (``sigmoid``, the default, or ``clip``; :mod:`bsel.spaces`).

Borrowed from stable-baselines3 (SB3):

- the architecture of SB3's ``MlpPolicy`` for PPO with ``net_arch=dict(pi=[64, 64], vf=[64, 64])``,
  ``activation_fn=nn.Tanh`` and a state-independent ``log_std`` (SB3's ``DiagGaussianDistribution``);
- the orthogonal initialisation of ``ActorCriticPolicy`` (gain sqrt(2) for hidden layers, 0.01 for the action
  output, 1 for the value output; :meth:`stable_baselines3.common.policies.BasePolicy.init_weights` semantics,
  here with an explicit ``torch.Generator`` so that a seed fixes the weights);
- the observation normalisation of SB3's ``VecNormalize``: ``clip((obs - mean) / sqrt(var + 1e-8), -10, 10)``
  with statistics from :class:`stable_baselines3.common.running_mean_std.RunningMeanStd` (see
  :meth:`ZonePolicy.set_obs_stats`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from bsel.spaces import STATE_DIM, log_jacobian, to_action, to_pre_action

__all__ = [
    "HIDDEN",
    "OBS_CLIP",
    "OBS_EPS",
    "ZonePolicy",
    "gaussian_log_prob",
    "normalize_obs",
    "pre_action_log_prob",
    "rows_mlp",
    "stacked_mlp",
]

#: Width of both hidden layers of actor and critic.
HIDDEN = 64
#: Normalised observations are clipped to ``[-OBS_CLIP, OBS_CLIP]`` (SB3 ``VecNormalize(clip_obs=10)``).
OBS_CLIP = 10.0
#: Added to the variance before the square root (SB3 ``VecNormalize(epsilon=1e-8)``).
OBS_EPS = 1e-8
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def normalize_obs(obs: torch.Tensor, mean: torch.Tensor, var: torch.Tensor) -> torch.Tensor:
    """``clip((obs - mean) / sqrt(var + 1e-8), -10, 10)``; shapes broadcast (``[P,N,6]`` with ``[P,1,6]``)."""
    return ((obs - mean) / torch.sqrt(var + OBS_EPS)).clamp(-OBS_CLIP, OBS_CLIP)


def stacked_mlp(x: torch.Tensor, layers: Sequence[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
    """Evaluate P MLPs at once: tanh after every layer but the last.

    Parameters
    ----------
    x : tensor ``[P, N, in]``
    layers : sequence of ``(W [P, out, in], b [P, out])``, ``nn.Linear`` weight layout.

    Returns
    -------
    tensor ``[P, N, out_last]``
    """
    h = x
    last = len(layers) - 1
    for i, (w, b) in enumerate(layers):
        h = torch.baddbmm(b.unsqueeze(1), h, w.transpose(1, 2))
        if i < last:
            h = torch.tanh(h)
    return h


def rows_mlp(x: np.ndarray, w1t, b1, w2t, b2, w3t, b3) -> np.ndarray:
    """P two-hidden-layer tanh MLPs in NumPy, MLP ``p`` at its own input ``x[p]``: ``[P, in] -> [P]``.

    The per-step form of the control loop and of PPO's rollout, where one row per policy is too small a batch
    for torch's per-call overhead. Layout: weights ``[P, in, out]`` (transposed ``nn.Linear``), biases
    ``[P, 1, out]``; the dtype of the arrays is kept.
    """
    h = np.tanh(x[:, None, :] @ w1t + b1)
    h = np.tanh(h @ w2t + b2)
    return (h @ w3t + b3)[:, 0, 0]


def gaussian_log_prob(x: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """Log density of ``N(mean, exp(log_std)^2)`` at ``x`` (pre-squash space), elementwise, broadcasting."""
    return -0.5 * ((x - mean) * torch.exp(-log_std)) ** 2 - log_std - _LOG_SQRT_2PI


def pre_action_log_prob(x: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor, clipped=False) -> torch.Tensor:
    """Log-probability of the *action* a pre-action sample ``x`` gives, in pre-action space, elementwise.

    For the ``sigmoid`` map (``clipped`` False) the Gaussian's log density :func:`gaussian_log_prob`. For the
    ``clip`` map a sample at or past a bound gives the bound, whatever its value: its log-probability is the
    Gaussian's log mass beyond the bound, ``log Phi((-1 - mean) / std)`` or ``log Phi((mean - 1) / std)``, and the
    density inside. Ratios of two policies of the same map are then ratios of the action distributions, so that
    moving the mean further past a bound, which changes no action, changes no ratio. ``clipped``: a bool or a bool
    tensor broadcasting against ``x``.
    """
    dens = gaussian_log_prob(x, mean, log_std)
    if not (bool(clipped.any()) if isinstance(clipped, torch.Tensor) else bool(clipped)):
        return dens
    std = torch.exp(log_std)
    below = torch.special.log_ndtr((-1.0 - mean) / std)
    above = torch.special.log_ndtr((mean - 1.0) / std)
    boxed = torch.where(x <= -1.0, below, torch.where(x >= 1.0, above, dens))
    return torch.where(torch.as_tensor(clipped), boxed, dens)


def _orthogonal_init(linear: nn.Linear, gain: float, generator: torch.Generator | None) -> None:
    nn.init.orthogonal_(linear.weight, gain=gain, generator=generator)
    nn.init.zeros_(linear.bias)


def _as_tensor(obs) -> tuple[torch.Tensor, bool]:
    if isinstance(obs, torch.Tensor):
        return obs.to(torch.float32), False
    return torch.as_tensor(np.asarray(obs, dtype=np.float32)), True


class ZonePolicy(nn.Module):
    """Actor-critic for one VAV zone: actor and critic 6->64->64->1 (tanh hidden), state-independent log-std.

    Parameters
    ----------
    hidden : int
        Hidden width (64 in the thesis).
    log_std_init : float
        Initial log standard deviation of the pre-squash Gaussian (SB3 default 0).
    generator : torch.Generator, optional
        Source of the initial weights; pass a seeded generator for reproducible initialisation.
    clipped : bool
        The action map: False the ``sigmoid`` squashing, True the ``clip`` map (:mod:`bsel.spaces`). Not part of
        the ``state_dict``; a :class:`~bsel.policies.bank.PolicyBank` carries it per policy.

    Attributes
    ----------
    actor, critic : nn.Sequential
        ``Linear(6,64), Tanh, Linear(64,64), Tanh, Linear(64,1)``. The actor outputs the pre-squash mean.
    log_std : nn.Parameter ``(1,)``
    obs_mean, obs_var : buffers ``(6,)``
        Frozen observation-normalisation statistics (in state units), applied before both networks.

    All methods accept observations ``[..., 6]`` as tensors (returning tensors) or array-likes (returning
    numpy).
    """

    def __init__(
        self,
        hidden: int = HIDDEN,
        log_std_init: float = 0.0,
        generator: torch.Generator | None = None,
        clipped: bool = False,
    ):
        super().__init__()
        self.clipped = bool(clipped)
        self.actor = nn.Sequential(
            nn.Linear(STATE_DIM, hidden),
            nn.Tanh(),
            nn.Linear(hidden, hidden),
            nn.Tanh(),
            nn.Linear(hidden, 1),
        )
        self.critic = nn.Sequential(
            nn.Linear(STATE_DIM, hidden),
            nn.Tanh(),
            nn.Linear(hidden, hidden),
            nn.Tanh(),
            nn.Linear(hidden, 1),
        )
        self.log_std = nn.Parameter(torch.full((1,), float(log_std_init)))
        self.register_buffer("obs_mean", torch.zeros(STATE_DIM))
        self.register_buffer("obs_var", torch.ones(STATE_DIM))
        for net, out_gain in ((self.actor, 0.01), (self.critic, 1.0)):
            _orthogonal_init(net[0], math.sqrt(2), generator)
            _orthogonal_init(net[2], math.sqrt(2), generator)
            _orthogonal_init(net[4], out_gain, generator)

    # -- normalisation ---------------------------------------------------------------------------------------
    def set_obs_stats(self, mean, var) -> None:
        """Freeze normalisation statistics, e.g. ``rms.mean, rms.var`` of an SB3 ``RunningMeanStd``."""
        self.obs_mean.copy_(torch.as_tensor(np.asarray(mean, dtype=np.float32)).reshape(STATE_DIM))
        self.obs_var.copy_(torch.as_tensor(np.asarray(var, dtype=np.float32)).reshape(STATE_DIM))

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        """SB3 ``VecNormalize`` convention: ``clip((obs - mean) / sqrt(var + 1e-8), -10, 10)``."""
        return normalize_obs(obs, self.obs_mean, self.obs_var)

    # -- actor -----------------------------------------------------------------------------------------------
    def mean_pre_action(self, obs: torch.Tensor) -> torch.Tensor:
        """Mean of the pre-squash Gaussian, shape ``obs.shape[:-1]``."""
        return self.actor(self.normalize(obs)).squeeze(-1)

    @property
    def std(self) -> torch.Tensor:
        """Standard deviation of the pre-squash Gaussian, shape ``(1,)``."""
        return torch.exp(self.log_std)

    def distribution(self, obs) -> torch.distributions.Normal:
        """The Gaussian over the **pre-squash** action ``x`` (batch shape ``obs.shape[:-1]``).

        The action is ``squash(x)``; use :meth:`log_prob` for densities of actions (it adds the Jacobian).
        """
        obs_t, _ = _as_tensor(obs)
        mu = self.mean_pre_action(obs_t)
        return torch.distributions.Normal(mu, torch.exp(self.log_std).expand_as(mu))

    def act(self, obs, deterministic: bool = True, generator: torch.Generator | None = None):
        """Action in [0.1, 1], shape ``obs.shape[:-1]``: ``to_action(mean)`` if deterministic, else a sample."""
        obs_t, to_np = _as_tensor(obs)
        with torch.no_grad():
            x = self.mean_pre_action(obs_t)
            if not deterministic:
                noise = torch.randn(x.shape, generator=generator, dtype=x.dtype)
                x = x + torch.exp(self.log_std) * noise
            a = to_action(x, self.clipped)
        return a.numpy() if to_np else a

    def log_prob(self, obs, action):
        """Log density of an action in [0.1, 1] (squashing Jacobian included), shape ``obs.shape[:-1]``.

        ``log p(a|s) = log N(x(a); mu(s), std^2) - log|da/dx|`` with ``x(a) = to_pre_action(a)``. Actions at the
        interval ends are clipped by :func:`bsel.spaces.unsquash` (finite log-odds) for the ``sigmoid`` map.
        """
        obs_t, to_np = _as_tensor(obs)
        act_t = torch.as_tensor(action, dtype=torch.float32)
        x = to_pre_action(act_t, self.clipped)
        lp = gaussian_log_prob(x, self.mean_pre_action(obs_t), self.log_std) - log_jacobian(x, self.clipped)
        return lp.detach().numpy() if to_np else lp

    # -- critic ----------------------------------------------------------------------------------------------
    def value(self, obs):
        """Critic's state value (units of the training reward), shape ``obs.shape[:-1]``."""
        obs_t, to_np = _as_tensor(obs)
        v = self.critic(self.normalize(obs_t)).squeeze(-1)
        return v.detach().numpy() if to_np else v
