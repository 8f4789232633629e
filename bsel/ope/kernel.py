"""Kernelized IPW for continuous actions, "GK" (Kallus & Zhou 2018; METHOD.md 4).

For P deterministic evaluation policies with actions ``a_e[p, t] = to_action(mu_p(s_t))``
(each policy's action map, :mod:`bsel.spaces`) and logged ``(s_t, a_t, r_t)``::

    w[p, t] = K((a_e[p, t] - a_t) / h) / h / q_t          K the standard normal pdf, h in action units [0.3]
    GK[p]    = (1/N) sum_t w[p, t] r_t                      (self_normalized=False, the thesis's estimator)
    SNGK[p]  = sum_t w[p, t] r_t / sum_t w[p, t]            (self_normalized=True)

``q_t`` is the behaviour density of the logged action, in 1/action units (``behaviour="density"``, e.g.
:meth:`bsel.ope.behaviour.BehaviourModel.density`), or 1 (``behaviour="thesis"``, as the original experiments did:
then the unnormalised GK is a kernel-weighted mean reward, not a value estimate in reward units, though the ranking
is the same whenever ``q`` is constant over the rows).

Limits. As ``h -> 0`` the self-normalised estimate tends to the discrete SNIPW estimate of the deterministic policy
(weights ``1[a_t = a_e] / q_t``) on data whose actions lie on a grid; with ``q = pi_b / delta`` (the discrete mass
over the grid spacing ``delta``) the unnormalised GK tends to the discrete IPW estimate when ``delta << h -> 0``
(a Riemann sum of the kernel over the grid). Both are checked in ``tests/ope/test_kernel.py``.

Rewards are negative (minus energy), so the *unnormalised* GK scores a policy whose actions are far from every
logged action close to 0, i.e. well: the kernel weight is small and the missing mass counts as reward 0. Read it
with the ``coverage`` diagnostic (share of logged actions within ``h`` of the policy's action), or use the
self-normalised variant, which has no such bias (its value is a weighted mean of logged rewards; with log-space
weights it is finite even where every kernel weight underflows: it then weights the nearest logged actions).
"""

from __future__ import annotations

import math

import numpy as np

from bsel.ope.base import (
    BaseEstimator,
    bootstrap_counts,
    check_1d,
    check_policy_array,
    effective_sample_size,
    percentile_interval,
)
from bsel.ope.ipw import check_no_support, ipw_bootstrap, ipw_value, snipw_bootstrap, snipw_value

__all__ = ["KernelizedIPW", "gaussian_kernel_log_weights"]

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
BEHAVIOURS = ("density", "thesis")


def gaussian_kernel_log_weights(logged_actions, eval_actions, bandwidth: float, log_behaviour_density=None):
    """``log( phi((a_e - a_t) / h) / h / q_t )``, ``[P, N]``; ``q_t = 1`` when ``log_behaviour_density`` is None."""
    d = (eval_actions - logged_actions[None, :]) / bandwidth
    lw = -0.5 * d * d - _LOG_SQRT_2PI - math.log(bandwidth)
    if log_behaviour_density is not None:
        lw = lw - log_behaviour_density[None, :]
    return lw


class KernelizedIPW(BaseEstimator):
    """GK: kernelized inverse probability weighting with a Gaussian kernel, vectorised over policies.

    Parameters
    ----------
    bandwidth : float, default 0.3
        Kernel bandwidth ``h`` in action units (fraction of maximum air flow).
    behaviour : {"density", "thesis"}, default "density"
        ``"density"``: divide by the behaviour density ``q_t`` passed in; ``"thesis"``: ``q_t = 1``.
    self_normalized : bool, default False
        Divide by the sum of the weights instead of N.
    no_support : {"min", "mean"} or float, default "min"
        Self-normalised estimate of a policy with all weights 0 (see :mod:`bsel.ope.ipw`).

    Example::

        KernelizedIPW(bandwidth=0.3).estimate_policy_value(rewards, logged_actions, eval_actions, behaviour_density)
    """

    def __init__(
        self, bandwidth: float = 0.3, *, behaviour: str = "density", self_normalized: bool = False, no_support="min"
    ):
        self.bandwidth = bandwidth
        self.behaviour = behaviour
        self.self_normalized = self_normalized
        self.no_support = no_support

    def _validate(self) -> None:
        h = self.bandwidth
        if isinstance(h, bool) or not isinstance(h, int | float | np.floating) or not (h > 0 and math.isfinite(h)):
            raise ValueError(f"bandwidth must be a finite number > 0 (action units), got {h!r}")
        if self.behaviour not in BEHAVIOURS:
            raise ValueError(f"behaviour must be one of {BEHAVIOURS}, got {self.behaviour!r}")
        if not isinstance(self.self_normalized, bool | np.bool_):
            raise ValueError(f"self_normalized must be a bool, got {self.self_normalized!r}")
        check_no_support(self.no_support)

    def _arrays(self, rewards, logged_actions, eval_actions, behaviour_density=None, log_behaviour_density=None):
        self._validate()
        r = check_1d(rewards, "rewards")
        a = check_1d(logged_actions, "logged_actions")
        if len(a) != len(r):
            raise ValueError(f"{len(r)} rewards but {len(a)} logged actions")
        ae, one = check_policy_array(eval_actions, len(r), "eval_actions")
        log_q = None
        if self.behaviour == "density":
            if log_behaviour_density is not None:
                log_q = check_1d(log_behaviour_density, "log_behaviour_density")
            elif behaviour_density is not None:
                q = check_1d(behaviour_density, "behaviour_density")
                if np.any(q <= 0):
                    raise ValueError("behaviour_density must be > 0")
                log_q = np.log(q)
            else:
                raise ValueError("behaviour='density' needs behaviour_density (or use behaviour='thesis': q = 1)")
            if len(log_q) != len(r):
                raise ValueError(f"{len(r)} rewards but {len(log_q)} behaviour densities")
        return r, a, ae, log_q, one

    def log_weights(self, logged_actions, eval_actions, behaviour_density=None, *, log_behaviour_density=None):
        """``log w [P, N]`` (see module docstring)."""
        n = len(np.asarray(logged_actions))
        _, a, ae, log_q, _ = self._arrays(np.zeros(n), logged_actions, eval_actions, behaviour_density,
                                          log_behaviour_density)  # fmt: skip
        return gaussian_kernel_log_weights(a, ae, float(self.bandwidth), log_q)

    def _value(self, r, lw):
        return snipw_value(r, lw, self.no_support) if self.self_normalized else ipw_value(r, lw)

    def _bootstrap(self, r, lw, counts):
        if self.self_normalized:
            return snipw_bootstrap(r, lw, counts, self.no_support)
        return ipw_bootstrap(r, lw, counts)

    def estimate_policy_value(
        self, rewards, logged_actions, eval_actions, behaviour_density=None, *, log_behaviour_density=None
    ):
        """Estimated value of each policy.

        Parameters
        ----------
        rewards : ``[N]``.
        logged_actions : ``[N]`` logged actions (action units).
        eval_actions : ``[P, N]`` (or ``[N]``) each policy's deterministic action in the logged states.
        behaviour_density : ``[N]`` behaviour density ``q_t > 0`` at the logged action (1/action units); not
            needed with ``behaviour="thesis"``. ``log_behaviour_density`` may be given instead.

        Returns
        -------
        ``[P]`` float64 (a float if ``eval_actions`` is 1-D).
        """
        r, a, ae, log_q, one = self._arrays(rewards, logged_actions, eval_actions, behaviour_density,
                                            log_behaviour_density)  # fmt: skip
        v = self._value(r, gaussian_kernel_log_weights(a, ae, float(self.bandwidth), log_q))
        return float(v[0]) if one else v

    def estimate_interval(
        self,
        rewards,
        logged_actions,
        eval_actions,
        behaviour_density=None,
        *,
        log_behaviour_density=None,
        ci_level: float = 0.95,
        n_bootstrap: int = 200,
        random_state: int = 0,
        block_length: int = 1,
    ) -> dict[str, np.ndarray]:
        """Point estimate and bootstrap percentile interval: ``{"mean", "low", "high"}``, each ``[P]``."""
        r, a, ae, log_q, _ = self._arrays(rewards, logged_actions, eval_actions, behaviour_density,
                                          log_behaviour_density)  # fmt: skip
        lw = gaussian_kernel_log_weights(a, ae, float(self.bandwidth), log_q)
        counts = bootstrap_counts(len(r), n_bootstrap, random_state, block_length)
        lo, hi = percentile_interval(self._bootstrap(r, lw, counts), ci_level)
        return {"mean": self._value(r, lw), "low": lo, "high": hi}

    def coverage(self, logged_actions, eval_actions) -> np.ndarray:
        """Share of logged actions within ``h`` of each policy's action, ``[P]``."""
        self._validate()
        a = check_1d(logged_actions, "logged_actions")
        ae, _ = check_policy_array(eval_actions, len(a), "eval_actions")
        if len(a) == 0:
            return np.zeros(len(ae))
        return (np.abs(ae - a[None, :]) <= float(self.bandwidth)).mean(1)

    def diagnostics(self, log_weights) -> dict[str, np.ndarray]:
        """``{"ess", "max_weight_share"}`` of ``log w [P, N]``, each ``[P]``."""
        ess, share = effective_sample_size(np.asarray(log_weights, dtype=float))
        return {"ess": ess, "max_weight_share": share}
