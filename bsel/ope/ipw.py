"""Inverse probability weighting on binned actions: IPW and self-normalised IPW (METHOD.md 4).

For logged rows ``(s_t, a_t, r_t)``, ``t = 1..N``, and P evaluation policies::

    w[p, t] = pi_e_p(bin(a_t) | s_t) / pi_b(bin(a_t) | s_t)
    IPW[p]   = (1/N) sum_t w[p, t] r_t
    SNIPW[p] = sum_t w[p, t] r_t / sum_t w[p, t]

Plain-array API in the style of Open Bandit Pipeline (``estimate_policy_value``, ``estimate_interval``), vectorised
over policies: probabilities ``[P, N]`` (or ``[N]`` for one policy) against behaviour probabilities ``[N]``.
The ``*_from_log_weights`` methods take ``log w [P, N]`` directly (the bank path computes the policies' bin masses
in log space, :func:`bsel.ope.api.bin_log_mass`).

A SNIPW estimate is a weighted mean of the logged rewards, so it lies within their range; scaling every weight of
a policy by the same factor leaves it unchanged. When every weight of a policy is 0 (no logged row falls where
the policy puts mass) it is undefined; it is then set by ``no_support`` (default ``"min"``: the smallest logged
reward, which ranks such a policy at or below every supported one) rather than NaN.
"""

from __future__ import annotations

import numpy as np
import torch

from bsel.ope.base import (
    BaseEstimator,
    bootstrap_counts,
    check_1d,
    check_policy_array,
    effective_sample_size,
    log_weights_from_probs,
    percentile_interval,
    scaled_weights,
)

__all__ = [
    "InverseProbabilityWeighting",
    "SelfNormalizedInverseProbabilityWeighting",
    "ipw_bootstrap",
    "ipw_value",
    "no_support_value",
    "snipw_bootstrap",
    "snipw_value",
    "WeightedSums",
    "estimate_from_sums",
    "weighted_estimate",
    "weighted_sums",
]


# -- the arithmetic, from log-weights [P, N] ------------------------------------------------------------------
def _gemm(counts: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``counts [B, N] @ x.T`` for ``x [P, N]``, float64, through torch (MKL, ``torch.get_num_threads()``).

    numpy's OpenBLAS runs a GEMM of this size on its own thread pool, whose threads spin-wait on a loaded machine
    (measured 3 ms to 300 ms for the same product while the library was training); torch honours the caller's
    thread setting.
    """
    return (torch.from_numpy(np.ascontiguousarray(counts)) @ torch.from_numpy(np.ascontiguousarray(x)).T).numpy()


def ipw_value(rewards: np.ndarray, log_w: np.ndarray) -> np.ndarray:
    """``mean_t w r`` per policy, ``[P]`` (exact: the per-policy scale is factored out and put back)."""
    return weighted_estimate(rewards, log_w, self_normalized=False)["value"]


def ipw_bootstrap(rewards: np.ndarray, log_w: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Bootstrap IPW estimates ``[B, P]`` for resample counts ``[B, N]`` (:func:`bsel.ope.base.bootstrap_counts`)."""
    return weighted_estimate(rewards, log_w, self_normalized=False, counts=counts)["boot"]


def snipw_value(rewards: np.ndarray, log_w: np.ndarray, no_support="min") -> np.ndarray:
    """``sum w r / sum w`` per policy, ``[P]``; ``no_support`` where all weights are 0."""
    return weighted_estimate(rewards, log_w, self_normalized=True, no_support=no_support)["value"]


def snipw_bootstrap(rewards: np.ndarray, log_w: np.ndarray, counts: np.ndarray, no_support="min") -> np.ndarray:
    """Bootstrap SNIPW estimates ``[B, P]`` (a resample without a supported row gets ``no_support``)."""
    return weighted_estimate(rewards, log_w, self_normalized=True, no_support=no_support, counts=counts)["boot"]


def no_support_value(rewards: np.ndarray, no_support) -> float:
    """The value given to a self-normalised estimate with zero total weight (see module docstring)."""
    if no_support == "min":
        return float(rewards.min()) if len(rewards) else 0.0
    if no_support == "mean":
        return float(rewards.mean()) if len(rewards) else 0.0
    val = float(no_support)
    if not np.isfinite(val):
        raise ValueError(f"no_support must be 'min', 'mean' or a finite number, got {no_support!r}")
    return val


def check_no_support(no_support) -> None:
    if isinstance(no_support, str):
        if no_support not in ("min", "mean"):
            raise ValueError(f"no_support must be 'min', 'mean' or a finite number, got {no_support!r}")
    elif not (isinstance(no_support, int | float) and np.isfinite(no_support)):
        raise ValueError(f"no_support must be 'min', 'mean' or a finite number, got {no_support!r}")


class WeightedSums:
    """The pieces of :func:`weighted_estimate` that do not depend on the estimator (see :func:`weighted_sums`):
    scaled weights ``w [P, N]`` and ``log max_t w`` ``m [P]``, ``w r``, the sums ``s1 = sum w``, ``s2 = sum w^2``,
    ``swr = sum w r``, and the bootstrap products ``counts @ (w r).T`` and ``counts @ w.T`` ``[B, P]`` (computed
    on first use). IPW and SNIPW on the same log-weights share one of these."""

    def __init__(self, rewards: np.ndarray, log_w: np.ndarray, counts: np.ndarray | None):
        self.w, self.m = scaled_weights(log_w)
        self.wr = self.w * rewards[None, :]
        self.s1, self.s2, self.swr = self.w.sum(1), (self.w * self.w).sum(1), self.wr.sum(1)
        self.counts = counts
        self._num: np.ndarray | None = None
        self._den: np.ndarray | None = None

    @property
    def num(self) -> np.ndarray:
        if self._num is None:
            self._num = _gemm(self.counts, self.wr)
        return self._num

    @property
    def den(self) -> np.ndarray:
        if self._den is None:
            self._den = _gemm(self.counts, self.w)
        return self._den


def weighted_sums(rewards: np.ndarray, log_w: np.ndarray, counts: np.ndarray | None = None) -> WeightedSums:
    """The weights of ``log_w [P, N]`` exponentiated once, with their sums (:class:`WeightedSums`)."""
    return WeightedSums(rewards, log_w, counts)


def estimate_from_sums(
    rewards: np.ndarray, sums: WeightedSums, *, self_normalized: bool, no_support="min"
) -> dict[str, np.ndarray | None]:
    """:func:`weighted_estimate` from precomputed :class:`WeightedSums` (same result)."""
    s1, s2, swr, m = sums.s1, sums.s2, sums.swr, sums.m
    n = max(len(rewards), 1)
    ess = np.divide(s1 * s1, s2, out=np.zeros_like(s1), where=s2 > 0)
    share = np.divide(1.0, s1, out=np.full_like(s1, np.nan), where=s1 > 0)
    boot = None
    if self_normalized:
        fallback = no_support_value(rewards, no_support)
        value = np.where(s1 > 0, swr / np.where(s1 > 0, s1, 1.0), fallback)
        if sums.counts is not None:
            num, den = sums.num, sums.den
            boot = np.where(den > 0, num / np.where(den > 0, den, 1.0), fallback)
    else:
        scale = np.exp(np.where(np.isfinite(m), m, -np.inf))
        value = scale * swr / n
        if sums.counts is not None:
            boot = sums.num * (scale / n)[None, :]
    return {"value": value, "boot": boot, "ess": ess, "max_weight_share": share}


def weighted_estimate(
    rewards: np.ndarray,
    log_w: np.ndarray,
    *,
    self_normalized: bool,
    no_support="min",
    counts: np.ndarray | None = None,
) -> dict[str, np.ndarray | None]:
    """Value, bootstrap values and weight diagnostics of P policies in one go (the bank path's fast route).

    The weights are exponentiated once; the bootstrap is ``counts @ (w r).T`` (and ``counts @ w.T``).

    Returns
    -------
    dict with ``value [P]``, ``boot [B, P]`` (None without ``counts``), ``ess [P]``, ``max_weight_share [P]``.
    """
    return estimate_from_sums(
        rewards, weighted_sums(rewards, log_w, counts), self_normalized=self_normalized, no_support=no_support
    )


# -- estimators ----------------------------------------------------------------------------------------------
class InverseProbabilityWeighting(BaseEstimator):
    """IPW: ``(1/N) sum_t pi_e(a_t|s_t) / pi_b(a_t|s_t) * r_t``, vectorised over policies.

    No hyperparameters. Example::

        InverseProbabilityWeighting().estimate_policy_value(rewards, action_probs_e, action_probs_b)
    """

    _self_normalized = False

    def __init__(self):
        pass

    def _value(self, rewards, log_w):
        return ipw_value(rewards, log_w)

    def _bootstrap(self, rewards, log_w, counts):
        return ipw_bootstrap(rewards, log_w, counts)

    def _log_w(self, rewards, action_probs_e, action_probs_b):
        r = check_1d(rewards, "rewards")
        pb = check_1d(action_probs_b, "action_probs_b")
        if len(pb) != len(r):
            raise ValueError(f"{len(r)} rewards but {len(pb)} behaviour probabilities")
        pe, one = check_policy_array(action_probs_e, len(r), "action_probs_e")
        return r, log_weights_from_probs(pe, pb[None, :]), one

    def importance_weights(self, action_probs_e, action_probs_b) -> np.ndarray:
        """``pi_e / pi_b``, same shape as ``action_probs_e``."""
        pb = check_1d(action_probs_b, "action_probs_b")
        pe, one = check_policy_array(action_probs_e, len(pb), "action_probs_e")
        w = np.exp(log_weights_from_probs(pe, pb[None, :]))
        return w[0] if one else w

    def estimate_policy_value(self, rewards, action_probs_e, action_probs_b):
        """Estimated value of each policy.

        Parameters
        ----------
        rewards : ``[N]`` logged rewards.
        action_probs_e : ``[P, N]`` (or ``[N]``) probability each evaluation policy gives the logged action (bin).
        action_probs_b : ``[N]`` behaviour probability of the logged action (bin), > 0.

        Returns
        -------
        ``[P]`` float64 (a float if ``action_probs_e`` is 1-D).
        """
        r, lw, one = self._log_w(rewards, action_probs_e, action_probs_b)
        v = self._value(r, lw)
        return float(v[0]) if one else v

    def estimate_policy_value_from_log_weights(self, rewards, log_weights) -> np.ndarray:
        """Estimated value ``[P]`` from ``log w [P, N]`` (``-inf`` allowed: zero weight)."""
        r = check_1d(rewards, "rewards")
        lw, _ = check_policy_array(log_weights, len(r), "log_weights", allow_inf=True)
        if np.any(lw == np.inf):
            raise ValueError("log_weights contain +inf")
        return self._value(r, lw)

    def estimate_interval(
        self,
        rewards,
        action_probs_e,
        action_probs_b,
        *,
        ci_level: float = 0.95,
        n_bootstrap: int = 200,
        random_state: int = 0,
        block_length: int = 1,
    ) -> dict[str, np.ndarray]:
        """Point estimate and bootstrap percentile interval: ``{"mean", "low", "high"}``, each ``[P]``."""
        r, lw, _ = self._log_w(rewards, action_probs_e, action_probs_b)
        counts = bootstrap_counts(len(r), n_bootstrap, random_state, block_length)
        lo, hi = percentile_interval(self._bootstrap(r, lw, counts), ci_level)
        return {"mean": self._value(r, lw), "low": lo, "high": hi}

    def diagnostics(self, log_weights) -> dict[str, np.ndarray]:
        """``{"ess", "max_weight_share"}`` of ``log w [P, N]``, each ``[P]``."""
        ess, share = effective_sample_size(np.asarray(log_weights, dtype=float))
        return {"ess": ess, "max_weight_share": share}


class SelfNormalizedInverseProbabilityWeighting(InverseProbabilityWeighting):
    """SNIPW: ``sum_t w_t r_t / sum_t w_t`` with ``w_t = pi_e / pi_b``, vectorised over policies.

    Parameters
    ----------
    no_support : {"min", "mean"} or float, default "min"
        Estimate for a policy whose weights are all zero: the smallest logged reward (conservative), the mean
        logged reward (the behaviour's value), or a given number.
    """

    _self_normalized = True

    def __init__(self, *, no_support="min"):
        self.no_support = no_support

    def _value(self, rewards, log_w):
        check_no_support(self.no_support)
        return snipw_value(rewards, log_w, self.no_support)

    def _bootstrap(self, rewards, log_w, counts):
        check_no_support(self.no_support)
        return snipw_bootstrap(rewards, log_w, counts, self.no_support)
