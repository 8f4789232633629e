"""Gradient-based zero-cost proxies on a re-weighted logged trajectory: GN* and SNIP* (thesis 4.2; METHOD.md 4).

For each policy p of a bank and the logged trajectory ``(s_t, a_t, r_t)``, ``t = 1..N`` in time order:

1. ``log rho[p, t] = log pi_p(a_t | s_t) - log q(a_t | s_t)``: the policy's density of the logged action, the
   Jacobian of its action map included (:meth:`bsel.policies.bank.PolicyBank.log_prob` semantics), over the
   behaviour density (:meth:`bsel.ope.behaviour.BehaviourModel.log_density`, or ``q = 1`` with
   ``behaviour="thesis"``). Ratios are formed from log-densities only (the published code fed probabilities into
   ``exp(p - q)``).
2. Re-weighted rewards ``r^[p, t] = rho[p, t] r_t``; returns ``G[p, t] = sum_{k >= t} r^[p, k]`` (discount 1),
   normalised over t to zero mean and unit variance (all zero if G is constant, e.g. a zone without reheat).
   Normalisation makes G invariant to a common factor of a policy's ratios, so they are computed as
   ``exp(log rho - max_t log rho)``: exact, and no overflow or underflow to all-zero however far the policy is
   from the logs.
3. Advantage ``A[p, t] = G[p, t] - V_p(s_t)`` with the policy's own critic (a constant: no gradient).
4. PPO clipped surrogate loss ``L_p = -mean_t min(rho A, clip(rho, 1 - eps, 1 + eps) A)`` [eps 0.2] with the
   ratio ``rho = exp(log rho)`` carrying the gradient of ``log pi_p``. Its value is clamped to
   ``exp(+-max_log_ratio)`` in a straight-through way (value clamped, gradient of the unclamped log-ratio), so
   it never overflows to inf and no row's gradient is silently cut.
5. Back-propagation to the actor's linear-layer weights ``W1 [64, 6], W2 [64, 64], W3 [1, 64]`` (biases with
   ``include_biases=True``):

   ``GN*_p = sum_l ||dL_p / dW_l||_2`` (Frobenius norm of each layer's gradient), and
   ``SNIP*_p = sum_l sum |dL_p / dW_l * W_l|``.

All P policies take part in one batched forward and one batched backward pass over the stacked bank, never a
per-policy loop. Default (``backend="fused"``): the stacked actor and critic MLPs are evaluated and the actor
back-propagated analytically, chunk by chunk of policies (``[chunk, 64, N]`` activations, cache-sized; the
gradient of ``L_p`` only touches policy p's slice, so nothing but the per-policy norms is kept). Reference
(``backend="autograd"``): torch autograd of ``sum_p L_p`` through :meth:`PolicyBank.mean_pre_action` after
:meth:`PolicyBank.parameters_for_grad`; slice p of each gradient is exactly ``dL_p / dW``. The tests check both
against separate per-policy autograd passes through each :class:`~bsel.policies.network.ZonePolicy`.

Sign convention ("higher score = better policy" for all five methods). IPW, SNIPW and GK estimate a value in
reward units (minus energy), so higher is better as they stand. GN* and SNIP* are nonnegative magnitudes and are
used **as they are, higher = better**, as in the thesis (4.2: the selected policy is ``argmax`` of the proxy) and the
zero-cost-proxy literature it builds on (Abdelfattah et al. 2021; Lee et al. 2019: networks with larger gradient
norm / SNIP saliency on a task's data tend to be the better ones). Why it can work here: the loss only has gradient
where the logged trajectory, re-weighted towards the policy, is informative for that policy (rows it would
plausibly take, ``rho`` not clipped away, advantage not zero); a policy with no support on the logs gets
``rho ~ 0`` and (nearly) zero gradient, hence a low score. The sign of ``L`` itself does not matter (norms and
absolute values), so minimising ``-surrogate`` or maximising the surrogate gives the same scores. Negating the
proxies would make the scores "lower = better" and contradict the thesis's reported positive rank correlations
(GN* 0.65, SNIP* 0.66).

On nearly deterministic logs ``q`` is the same on every row, so it only rescales rho: the returns (normalised) do
not change, and the PPO clipping sees ratios far from 1 in one direction, which decides which rows give gradient.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from bsel.ope.base import BaseEstimator, check_1d, check_states
from bsel.ope.floor import check_action_floor, pre_action_floor
from bsel.policies.bank import PolicyBank
from bsel.policies.network import _LOG_SQRT_2PI, OBS_CLIP, OBS_EPS, gaussian_log_prob

__all__ = ["GradientProxy", "GradientScores", "actor_means", "normalised_returns"]

#: Policies x rows per chunk of the fused pass (keeps the [chunk, 64, N] activations cache-sized).
_CHUNK_ROWS = 8_000


def _tanh_backward(grad: torch.Tensor, y: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
    """``grad * (1 - y^2)`` for ``y = tanh(z)``, in one fused kernel (written to ``out`` if given; elementwise, so
    ``out`` may be ``grad`` or ``y``)."""
    if out is None:
        return torch.ops.aten.tanh_backward(grad, y)
    return torch.ops.aten.tanh_backward.grad_input(grad, y, grad_input=out)


_MINUS_ONE = torch.tensor(-1.0)


def _tanh_of_doubled(z2: torch.Tensor) -> torch.Tensor:
    """``tanh(z)`` from ``z2 = 2 z``, in place: ``2 sigmoid(2 z) - 1``.

    torch's float32 sigmoid kernel is about three times faster than its tanh on the CPUs measured (AVX2), and the
    activations are most of the fused pass's elementwise work. Absolute error below 2e-7 (tanh's own: 3e-8), i.e.
    a float32 rounding of an O(1) activation; the callers form ``2 z`` with doubled weights and biases, which is
    exact (a power-of-two scale commutes with every rounding), so only the sigmoid differs from ``tanh``.
    """
    return torch.add(_MINUS_ONE, z2.sigmoid_(), alpha=2.0, out=z2)


class _Forward:
    """The stacked actor (and critic) MLPs of a bank on one zone's observations, chunk by chunk of policies.

    One implementation for the gradient pass and :func:`actor_means`, so that the value estimators' means are
    those of the gradient pass bit for bit (same chunks, same operations). Chunks of ``max(1, _CHUNK_ROWS // N)``
    policies keep the ``[chunk, 64, N]`` activations cache-sized; their buffers are reused across chunks.
    """

    def __init__(self, bank: PolicyBank, states, *, critic: bool):
        t = bank.tensors
        self.t, self.p, self.critic = t, len(bank), critic
        self.obs = torch.tensor(np.asarray(states), dtype=torch.float32)
        self.n = n = self.obs.shape[0]
        self.chunk = max(1, _CHUNK_ROWS // max(n, 1))
        self.hdim = t["actor_w2"].shape[1]
        self.obs_sd = s = torch.sqrt(t["obs_var"] + OBS_EPS)  # normalize_obs, [P, 6]
        m = t["obs_mean"]
        self.o_t = self.obs.t()
        # Whether a policy's normaliser clips none of these observations (checked exactly from the column minima
        # and maxima, PolicyBank._forward's test); a chunk folds the normalisation into its first layers when
        # this holds for all its policies.
        o_min, o_max = self.obs.min(0).values, self.obs.max(0).values
        self.unclipped = (((o_max - m) / s <= OBS_CLIP).all(1) & ((o_min - m) / s >= -OBS_CLIP).all(1)).tolist()
        # Per-bank constants, once (not per chunk): the layers' weights and biases doubled (for
        # _tanh_of_doubled; exact), and the first layers with the normalisation folded in.
        self.layers = {}
        for net in ("actor", "critic") if critic else ("actor",):
            w1, b1 = 2.0 * t[f"{net}_w1"], 2.0 * t[f"{net}_b1"]
            w1f = w1 / s.unsqueeze(1)
            b1f = b1 - torch.bmm(w1f, m.unsqueeze(2)).squeeze(2)
            self.layers[net] = (w1, b1.unsqueeze(2), w1f, b1f, 2.0 * t[f"{net}_w2"], 2.0 * t[f"{net}_b2"].unsqueeze(2),
                                t[f"{net}_w3"], t[f"{net}_b3"].unsqueeze(2))  # fmt: skip
        self._bufs = [self.buffer() for _ in range(4 if critic else 2)]

    def buffer(self) -> torch.Tensor:
        """An empty ``[chunk, 64, N]`` float32 buffer."""
        return torch.empty(self.chunk, self.hdim, self.n)

    def _mlp(self, net: str, lo: int, hi: int, fold: bool, xn: torch.Tensor, buf1: torch.Tensor, buf2: torch.Tensor):
        """Hidden activations ``h1, h2 [c, 64, N]`` and output ``[c, N]`` of ``net`` for policies ``lo:hi``."""
        w1, b1, w1f, b1f, w2, b2, w3, b3 = (a[lo:hi] for a in self.layers[net])
        c, hdim, n = hi - lo, self.hdim, self.n
        if fold:  # one GEMM for the chunk on the raw observations
            z1 = torch.addmm(b1f.reshape(-1, 1), w1f.reshape(c * hdim, -1), self.o_t, out=buf1[:c].view(c * hdim, n))
            z1 = z1.view(c, hdim, n)
        else:  # the normalised, clipped observations
            z1 = torch.baddbmm(b1, w1, xn.transpose(1, 2), out=buf1[:c])
        h1 = _tanh_of_doubled(z1)
        h2 = _tanh_of_doubled(torch.baddbmm(b2, w2, h1, out=buf2[:c]))
        return h1, h2, torch.baddbmm(b3, w3, h2).squeeze(1)

    def chunks(self):
        """For each chunk: ``(lo, hi, xn [c, N, 6], h1, h2 [c, 64, N], mu [c, N], v [c, N] or None)``; the
        activations live in reused buffers (valid until the next chunk)."""
        t, o_t = self.t, self.o_t
        for lo in range(0, self.p, self.chunk):
            hi = min(self.p, lo + self.chunk)
            m, s = t["obs_mean"][lo:hi], self.obs_sd[lo:hi]
            # normalised, clipped observations, stored [c, 6, N] (the layout the products below read fastest)
            xn = ((o_t.unsqueeze(0) - m.unsqueeze(2)) / s.unsqueeze(2)).clamp_(-OBS_CLIP, OBS_CLIP).transpose(1, 2)
            fold = all(self.unclipped[lo:hi])
            h1, h2, mu = self._mlp("actor", lo, hi, fold, xn, self._bufs[0], self._bufs[1])
            v = self._mlp("critic", lo, hi, fold, xn, self._bufs[2], self._bufs[3])[2] if self.critic else None
            yield lo, hi, xn, h1, h2, mu, v


def actor_means(bank: PolicyBank, states) -> np.ndarray:
    """Pre-squash means ``[P, N]`` float64 of every policy of ``bank`` at ``states [N, 6]``.

    The actor pass of :class:`GradientProxy` (``backend="fused"``) without the critic and the backward pass: the
    same numbers as its ``mean_pre_action`` bit for bit, and :meth:`PolicyBank.mean_pre_action` up to float32
    rounding (its tanh kernel; see :func:`_tanh_of_doubled`).
    """
    states = check_states(states)
    out = torch.empty(len(bank), len(states), dtype=torch.float64)
    if len(bank) and len(states):
        with torch.no_grad():
            for lo, hi, _, _, _, mu, _ in _Forward(bank, states, critic=False).chunks():
                out[lo:hi] = mu
    return out.numpy()


def normalised_returns(log_rho, rewards) -> np.ndarray:
    """Returns-to-go of the re-weighted rewards, normalised per policy: ``[P, N]`` float64.

    Parameters
    ----------
    log_rho : ``[P, N]`` (or ``[N]``) log importance ratios; ``-inf`` allowed (ratio 0).
    rewards : ``[N]`` logged rewards in time order.

    ``G[p, t] = sum_{k >= t} rho[p, k] r_k``, then ``(G - mean_t G) / std_t G`` (population std). The ratios are
    rescaled per policy by ``exp(-max_t log rho)`` first (the normalised returns do not depend on a common
    factor). Constant returns (spread at rounding level, e.g. all rewards 0) normalise to 0.
    """
    lr = torch.as_tensor(np.asarray(log_rho, dtype=np.float64))
    if lr.dim() == 1:
        lr = lr.unsqueeze(0)
    return _normalised_returns(lr, torch.as_tensor(np.asarray(rewards, dtype=np.float64))).numpy()


def _normalised_returns(lr: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
    """float64 ``[c, N]`` log-ratios and ``[N]`` rewards -> normalised returns ``[c, N]``."""
    if lr.shape[1] == 0:
        return lr.clone()
    m = lr.max(1, keepdim=True).values
    m = torch.where(torch.isfinite(m), m, torch.zeros_like(m))
    rhat = torch.exp(lr - m) * rewards
    g = rhat.flip(1).cumsum(1).flip(1)
    mean = g.mean(1, keepdim=True)
    sd = g.std(1, unbiased=False, keepdim=True)
    scale = g.abs().max(1, keepdim=True).values
    ok = sd > 1e-12 * scale.clamp_min(1e-300)
    return torch.where(ok, (g - mean) / torch.where(ok, sd, torch.ones_like(sd)), torch.zeros_like(g))


def _pre_floor(bank: PolicyBank, floor: np.ndarray) -> torch.Tensor:
    """The floor ``[N]`` in the policies' pre-action space, float32: ``[N]`` when every policy has the same action
    map, else ``[P, N]``."""
    flags = bank.clipped.numpy().astype(bool)
    if flags.all() or not flags.any():
        return torch.as_tensor(pre_action_floor(floor, bool(flags.all())), dtype=torch.float32)
    by_map = {f: pre_action_floor(floor, f) for f in (False, True)}
    return torch.as_tensor(np.stack([by_map[bool(f)] for f in flags]), dtype=torch.float32)


def _clip_mean(mu64: torch.Tensor, x_floor: torch.Tensor | None) -> torch.Tensor:
    """``max(mu, x_floor)`` in float64 (``mu`` unchanged without a floor)."""
    return mu64 if x_floor is None else torch.maximum(mu64, x_floor.double().expand_as(mu64))


@dataclass
class GradientScores:
    """Output of :meth:`GradientProxy.score` for P policies.

    Attributes
    ----------
    gn, snip : ``[P]`` GN* and SNIP* scores (>= 0, higher = better).
    log_rho : ``[P, N]`` float64 log importance ratios of the logged actions.
    mean_pre_action : ``[P, N]`` float64 the policies' pre-squash means at the logged states (reusable by the
        value estimators: one actor pass serves all five methods).
    coverage : ``[P]`` share of logged actions within 3 standard deviations of the policy's pre-squash mean (the
        clipped mean with an ``action_floor``).
    loss : ``[P]`` the PPO surrogate loss of each policy.
    """

    gn: np.ndarray
    snip: np.ndarray
    log_rho: np.ndarray
    mean_pre_action: np.ndarray
    coverage: np.ndarray
    loss: np.ndarray


class GradientProxy(BaseEstimator):
    """GN* and SNIP* for a whole bank from one backward pass (module docstring).

    Parameters
    ----------
    clip_eps : float, default 0.2
        PPO clipping epsilon.
    include_biases : bool, default False
        Also count the linear layers' biases (the thesis uses the weights).
    max_log_ratio : float, default 20.0
        The PPO ratio's value is clamped to ``[exp(-m), exp(m)]`` (straight-through).
    max_ratio : float or None, default None
        Optional cap on the importance ratios of the re-weighted rewards (none in the thesis).
    backend : {"fused", "autograd"}, default "fused"
        ``"fused"``: forward and analytic backward of the stacked actor MLPs in chunks of policies (cache-sized,
        nothing but the per-policy scores is kept); ``"autograd"``: torch autograd through
        :meth:`PolicyBank.mean_pre_action` after :meth:`PolicyBank.parameters_for_grad`, one backward pass for the
        whole bank. Both give the same scores up to float32 rounding (checked in the tests against separate
        per-policy autograd passes); "fused" is several times faster.
    """

    def __init__(
        self,
        *,
        clip_eps: float = 0.2,
        include_biases: bool = False,
        max_log_ratio: float = 20.0,
        max_ratio: float | None = None,
        backend: str = "fused",
    ):
        self.clip_eps = clip_eps
        self.include_biases = include_biases
        self.max_log_ratio = max_log_ratio
        self.max_ratio = max_ratio
        self.backend = backend

    def _validate(self) -> None:
        if not (isinstance(self.clip_eps, int | float) and 0 < self.clip_eps < 1):
            raise ValueError(f"clip_eps must be in (0, 1), got {self.clip_eps!r}")
        if not (isinstance(self.max_log_ratio, int | float) and 0 < self.max_log_ratio <= 80):
            raise ValueError(f"max_log_ratio must be in (0, 80], got {self.max_log_ratio!r}")
        if self.max_ratio is not None and not (isinstance(self.max_ratio, int | float) and self.max_ratio > 0):
            raise ValueError(f"max_ratio must be None or > 0, got {self.max_ratio!r}")
        if self.backend not in ("fused", "autograd"):
            raise ValueError(f"backend must be 'fused' or 'autograd', got {self.backend!r}")

    def score(
        self, bank: PolicyBank, states, actions, rewards, log_behaviour_density, *, action_floor=None
    ) -> GradientScores:
        """GN* and SNIP* of every policy of ``bank`` on one logged trajectory.

        Parameters
        ----------
        bank : P policies (not modified).
        states : ``[N, 6]`` logged states, time order.
        actions : ``[N]`` logged actions.
        rewards : ``[N]`` logged rewards.
        log_behaviour_density : ``[N]`` ``log q(a_t | s_t)`` (zeros for ``q = 1``).
        action_floor : ``None`` (the policies as they are) or the floor, a number or ``[N]`` (fraction of the
            maximum air flow): the proxies of the clipped policies ``max(action, floor)``.

        The clipped policy here is the Gaussian about the *clipped mean* ``max(mu, x_f)`` (``x_f`` the floor in
        the policy's pre-action space, :func:`bsel.ope.floor.pre_action_floor`), with zero gradient where the
        mean is clipped (``mu <= x_f``: there the deployed action does not move with the weights). The exact
        clipped distribution is ill-posed for these proxies: it has a point mass at the floor, and a mass
        (``Phi((x_f - mu) / sigma)``) over a density ``q`` is no ratio in the surrogate's sense (its size would
        depend on the action units), and it keeps a gradient through the Gaussian's tail for a policy whose
        deployed action never leaves the floor. With the clipped mean, two policies held at the floor on every
        logged row both get exactly 0, like any deployed policy that does not respond to its weights there.
        """
        self._validate()
        states = check_states(states)
        actions = check_1d(actions, "actions")
        rewards = check_1d(rewards, "rewards")
        log_q = check_1d(log_behaviour_density, "log_behaviour_density")
        n = len(actions)
        if not (len(states) == len(rewards) == len(log_q) == n):
            raise ValueError("states, actions, rewards and log_behaviour_density must have the same length N")
        p = len(bank)
        if n == 0 or p == 0:
            z = np.zeros(p)
            return GradientScores(z, z.copy(), np.zeros((p, n)), np.zeros((p, n)), z.copy(), z.copy())
        x_floor = None if action_floor is None else _pre_floor(bank, check_action_floor(action_floor, n))
        if self.backend == "autograd":
            return self._score_autograd(bank, states, actions, rewards, log_q, x_floor)
        return self._score_fused(bank, states, actions, rewards, log_q, x_floor)

    # -- shared pieces ---------------------------------------------------------------------------------------
    def _returns_ratio_targets(self, log_rho64: torch.Tensor, rewards64: torch.Tensor) -> torch.Tensor:
        """Normalised returns ``[c, N]`` float64 (ratios capped at ``max_ratio`` if set)."""
        lr = log_rho64
        if self.max_ratio is not None:
            lr = lr.clamp(max=math.log(self.max_ratio))
        return _normalised_returns(lr, rewards64)

    def _coverage(self, x: torch.Tensor, mu: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
        xx = x if x.dim() == 2 else x.unsqueeze(0)  # per-policy pre-actions [P, N] when the action maps differ
        return ((xx - mu).abs() <= 3.0 * std.unsqueeze(1)).double().mean(1)

    # -- fused forward + analytic backward -------------------------------------------------------------------
    def _score_fused(self, bank, states, actions, rewards, log_q, x_floor=None) -> GradientScores:
        t = bank.tensors
        p, n = len(bank), len(actions)
        # [N], or [P, N] when the policies' action maps differ (bsel.spaces)
        x_all = bank.pre_action(torch.tensor(actions, dtype=torch.float32))
        jac_all = bank.log_jacobian(x_all)
        per_policy = x_all.dim() == 2
        lq = torch.as_tensor(log_q, dtype=torch.float32)
        r64 = torch.as_tensor(rewards, dtype=torch.float64)
        eps, mlr = float(self.clip_eps), float(self.max_log_ratio)
        with_b = bool(self.include_biases)
        out_lr = torch.empty(p, n, dtype=torch.float64)
        out_mu = torch.empty(p, n, dtype=torch.float64)
        out_loss = torch.empty(p, dtype=torch.float64)
        with torch.no_grad():
            fwd = _Forward(bank, states, critic=True)
            log_std_all = t["log_std"].unsqueeze(1)  # [P, 1]
            inv_std_all = torch.exp(-log_std_all)  # gaussian_log_prob
            inv_var_all = torch.exp(-2.0 * log_std_all)  # d log N(x; mu, s) / d mu = (x - mu) / s^2
            # Gradients of one chunk, written by the products of the backward pass (buffers reused across chunks).
            chunk = fwd.chunk
            shapes = [t["actor_w1"].shape[1:], t["actor_w2"].shape[1:], t["actor_w3"].shape[1:]]
            if with_b:
                shapes += [t["actor_b1"].shape[1:], t["actor_b2"].shape[1:], t["actor_b3"].shape[1:]]
            grad_bufs = [torch.empty(chunk, *sh) for sh in shapes]
            weights = [t["actor_w1"], t["actor_w2"], t["actor_w3"]]
            if with_b:
                weights += [t["actor_b1"], t["actor_b2"], t["actor_b3"]]
            out_gn = torch.zeros(p, dtype=torch.float64)
            out_snip = torch.zeros(p, dtype=torch.float64)
            buf_b, buf_c = fwd.buffer(), fwd.buffer()
            for lo, hi, xn, h1, h2, mu, v in fwd.chunks():
                c = hi - lo
                x, jac = (x_all[lo:hi], jac_all[lo:hi]) if per_policy else (x_all, jac_all)
                out_mu[lo:hi] = mu
                if x_floor is not None:  # the clipped mean (see score); mu is not needed unclipped below
                    xf = x_floor[lo:hi] if x_floor.dim() == 2 else x_floor
                    free = mu > xf
                    mu = torch.where(free, mu, xf)
                grads = [g[:c] for g in grad_bufs]
                w2, w3 = t["actor_w2"][lo:hi], t["actor_w3"][lo:hi]
                # log rho = gaussian_log_prob(x, mu, log_std) - jac - lq, in place
                log_rho = (x - mu).mul_(inv_std_all[lo:hi]).pow_(2).mul_(-0.5)
                log_rho.sub_(log_std_all[lo:hi]).sub_(_LOG_SQRT_2PI).sub_(jac).sub_(lq)  # [c, N]
                lr64 = out_lr[lo:hi].copy_(log_rho)
                adv = (self._returns_ratio_targets(lr64, r64) - v.double()).float()
                ratio = log_rho.clamp(-mlr, mlr).exp_()
                unclipped = ratio * adv
                clipped = ratio.clamp_(1 - eps, 1 + eps).mul_(adv)
                surr = torch.minimum(unclipped, clipped)
                out_loss[lo:hi] = surr.mean(1).neg_()
                # dL/dlog_rho: the unclipped branch is active where it is the minimum (ties: both branches have
                # the same derivative inside the clip range, and A = 0 outside it); straight-through clamp.
                g_lr = torch.where(unclipped <= clipped, unclipped, 0.0).mul_(-1.0 / n)
                g_mu = g_lr.mul_(x - mu).mul_(inv_var_all[lo:hi])
                if x_floor is not None:
                    g_mu = torch.where(free, g_mu, 0.0)
                g3 = g_mu.unsqueeze(1)  # [c, 1, N]
                torch.bmm(g3, h2.transpose(1, 2), out=grads[2])  # dW3 [c, 1, 64]
                # h2 is not needed after dW3: its buffer takes gh2 = (1 - h2^2) * (W3^T g3)  [c, 64, N]
                gh2 = _tanh_backward(torch.mul(w3.transpose(1, 2), g3, out=buf_b[:c]), h2, out=h2)
                torch.bmm(gh2, h1.transpose(1, 2), out=grads[1])  # dW2 [c, 64, 64]
                gh1 = _tanh_backward(torch.bmm(w2.transpose(1, 2), gh2, out=buf_c[:c]), h1, out=buf_c[:c])
                torch.bmm(gh1, xn, out=grads[0])  # dW1 [c, 64, 6]
                if with_b:
                    torch.sum(gh1, 2, out=grads[3])
                    torch.sum(gh2, 2, out=grads[4])
                    torch.sum(g3, 2, out=grads[5])
                for gr, w in zip(grads, weights, strict=True):
                    gr = gr.reshape(c, -1).double()
                    out_gn[lo:hi] += gr.norm(dim=1)
                    out_snip[lo:hi] += gr.mul_(w[lo:hi].reshape(c, -1)).abs_().sum(1)
        std = torch.exp(t["log_std"].double())
        return GradientScores(
            gn=out_gn.numpy(),
            snip=out_snip.numpy(),
            log_rho=out_lr.numpy(),
            mean_pre_action=out_mu.numpy(),
            coverage=self._coverage(x_all.double(), _clip_mean(out_mu, x_floor), std).numpy(),
            loss=out_loss.numpy(),
        )

    # -- reference: torch autograd over the stacked bank -----------------------------------------------------
    def _score_autograd(self, bank, states, actions, rewards, log_q, x_floor=None) -> GradientScores:
        p = len(bank)
        # A shallow copy: new tensor objects sharing storage, so parameters_for_grad leaves `bank` untouched
        # (no data copied; for this read-only use the same guarantee as bank.clone()).
        work = PolicyBank(dict(bank.tensors), list(bank.ids), bank.clipped)
        params = work.parameters_for_grad(include_biases=bool(self.include_biases))
        obs = torch.tensor(states, dtype=torch.float32)
        x = work.pre_action(torch.tensor(actions, dtype=torch.float32))
        log_std = work.log_std.detach().unsqueeze(1)
        r64 = torch.as_tensor(rewards, dtype=torch.float64)
        eps, m = float(self.clip_eps), float(self.max_log_ratio)
        with torch.enable_grad():
            mu = work.mean_pre_action(obs)  # [P, N], graph to the actor weights
            mu_c = mu if x_floor is None else torch.where(mu > x_floor, mu, x_floor)  # no gradient where clipped
            log_pi = gaussian_log_prob(x, mu_c, log_std) - work.log_jacobian(x)
            log_rho = log_pi - torch.as_tensor(log_q, dtype=torch.float32)
            with torch.no_grad():
                g = self._returns_ratio_targets(log_rho.detach().double(), r64)
                values = work.value(obs).double()
            adv = (g - values).float()
            lr_c = log_rho + (log_rho.clamp(-m, m) - log_rho).detach()  # straight-through clamp
            ratio = torch.exp(lr_c)
            surr = torch.minimum(ratio * adv, ratio.clamp(1 - eps, 1 + eps) * adv)
            loss = -surr.mean(1)  # [P]
            grads = torch.autograd.grad(loss.sum(), params)
        gn = torch.zeros(p, dtype=torch.float64)
        snip = torch.zeros(p, dtype=torch.float64)
        for gr, w in zip(grads, params, strict=True):
            gr = gr.reshape(p, -1).double()
            gn += gr.norm(dim=1)
            snip += (gr * w.detach().reshape(p, -1).double()).abs().sum(1)
        mu64 = mu.detach().double()
        return GradientScores(
            gn=gn.numpy(),
            snip=snip.numpy(),
            log_rho=log_rho.detach().double().numpy(),
            mean_pre_action=mu64.numpy(),
            coverage=self._coverage(
                x.double(), _clip_mean(mu64, x_floor), torch.exp(log_std.squeeze(1).double())
            ).numpy(),
            loss=loss.detach().double().numpy(),
        )
