"""Score and rank a whole policy bank on one zone's logs with the five OPE methods (METHOD.md 3-4).

Entry points::

    score_policies(method, bank, data, *, reward="heating", random_state=0, n_bootstrap=200, **options) -> OPEResult
    score_methods(methods, bank, data, **kw) -> dict[str, OPEResult]
    rank_zone(methods, bank, data, **kw) -> DataFrame   # long: one row per (policy, method)
    rank_zones(methods, bank, zones, **kw) -> DataFrame # rank_zone of many zones, one zone per thread

``method`` is one of :data:`METHODS` (``"gn*"`` and ``"snip*"`` are accepted too). A higher score means a better
policy for every method (value estimators in reward units, minus kWh per step; the gradient proxies by the
thesis's convention, :mod:`bsel.ope.gradient`). Everything is batched over the P policies of the bank: one actor
pass gives the pre-squash means for all methods, one critic pass and one backward pass give GN* and SNIP* (both
from the same gradients), the behaviour model is fitted once per zone and one bootstrap resampling ``[B, N]`` serves
every value estimator and policy (so their intervals are paired). :func:`score_methods` / :func:`rank_zone` share
all of that across methods; :func:`score_policies` computes what its one method needs.

Threads
-------
A bank of P policies is split into ``min(torch.get_num_threads(), P // MIN_BLOCK_POLICIES)`` contiguous blocks, each
scored by a thread of its own with one intra-op torch thread (the zone-level pieces, behaviour model, ``log q`` and
bootstrap counts, are computed once beforehand and shared). Every policy's numbers are computed by the same
operations whatever the block, so the results do not depend on the thread count (``tests/ope/test_api.py``). One
block per thread rather than torch's per-operation OpenMP threads: each thread runs long stretches without waiting
for the other, which matters when another process keeps a core busy (OpenMP threads then wait for each other at
every small operation). On a busy machine ``torch.set_num_threads(1)`` scores in the calling thread.
Many zones (:func:`rank_zones`) are scored one zone per thread instead, each zone serially with one torch thread:
no zone-level piece (behaviour model, ``log q``, tables) then waits for the other threads, and each zone's numbers
are those of ``rank_zone`` with one thread, bit for bit.

What each method uses
---------------------
IPW, SNIPW: ``w_t = pi_e(bin(a_t) | s_t) / pi_b(bin(a_t) | s_t)``. ``pi_e`` of a bin is the exact mass the policy's
squashed Gaussian puts on it, ``Phi((x_hi - mu) / sigma) - Phi((x_lo - mu) / sigma)`` with the edges mapped to
pre-squash space (:func:`bin_log_mass`, computed in log space; a mass needs no Jacobian). ``pi_b`` is the smoothed
conditional bin frequency of :class:`~bsel.ope.behaviour.BehaviourModel`.
GK: the deterministic action ``squash(mu(s_t))``, the kernel of :class:`~bsel.ope.kernel.KernelizedIPW` and the
behaviour density ``q`` (or ``q = 1`` with ``behaviour="thesis"``).
GN*, SNIP*: ``rho_t = pi_e(a_t | s_t) / q(a_t | s_t)`` with the policy's density (Jacobian included) and the same
``q`` (:class:`~bsel.ope.gradient.GradientProxy`).

The clipped policy (``action_floor``)
-------------------------------------
The building raises every action to the zone's ventilation floor ``f`` (the model's minimum fraction), so what it
runs is ``max(action, f)``. With ``action_floor`` every method scores that clipped policy (``None``, the default:
the policies as they are, by the same code path as before). GK: the deterministic action ``max(squash(mu), f)``.
IPW, SNIPW: the clipped policy's mass per bin, the Gaussian's mass below ``f`` moved onto the bin that holds
``f`` (that bin's mass runs from ``-inf`` to its upper edge; bins wholly below ``f`` get 0), in each action map's
pre-action space (:mod:`bsel.ope.floor`). GN*, SNIP*: the Gaussian about the clipped mean ``max(mu, x_f)`` with
zero gradient where the mean is clipped (:meth:`~bsel.ope.gradient.GradientProxy.score` says why not the point
mass). Two policies whose deterministic actions are below ``f`` on every row are then the same for GK and get 0
from GN*/SNIP*; IPW/SNIPW evaluate the stochastic clipped policies, which still differ by their Gaussians' mass
above the floor's bin (``tests/ope/test_floor.py``). ``info["action_floor"]`` records the floor used.

Nearly deterministic logs (the default controller)
--------------------------------------------------
With one constant action per zone the action has a single Freedman-Diaconis bin: ``pi_b = 1`` on it and, the outer
bins being open-ended, every policy puts mass 1 on it, so IPW and SNIPW give **every policy the behaviour's mean
reward**: the logs contain no information to rank policies by binned importance weighting (the ranks are all tied;
``info["notes"]`` says so). GK then measures how close each policy's deterministic action is to the logged constant,
weighted by the rewards (``q`` is the same on every row, so it only scales the scores); its ``coverage`` is 0 or 1
per row. GN*/SNIP* see the same: ``rho`` varies only through the policy's density at the constant. No estimate
divides by zero or returns NaN: weights are formed in log space, self-normalised estimates with zero total weight
take the ``no_support`` value, and ``ess`` / ``coverage`` in the diagnostics report how much of the log supports
each policy. Logs with exploration (e.g. ``B_Denver_jan_explore.csv``) are needed for IPW/SNIPW to say anything.

Options (``**options``; each method ignores those it does not use; an unknown name is a ``TypeError``)
-------------------------------------------------------------------------------------------------------
bandwidth [0.3]                 GK kernel bandwidth h, action units.
behaviour ["density"]           "density" or "thesis" (q = 1) for GK, GN*, SNIP*.
self_normalized [True]          GK: self-normalised variant (the default; ``False`` is the thesis's plain form).
                                All bsel rewards are <= 0, so the plain form gives a policy whose actions never come
                                near the logged ones a weight ~0 and hence the *highest* score: it ranks by lack of
                                overlap. Measured on B_Denver (96 policies, January ground truth, all-zones):
                                mean Spearman -0.63 and Regret@5 0.60 for the plain form, +0.15 and 0.09
                                self-normalised (``bsel metrics``).
no_support ["min"]              SNIPW / self-normalised GK with all weights 0: "min", "mean" or a number.
smoothing [1.0], prior ["marginal"], max_action_bins [100], max_state_bins [5], state_dims [None],
density_bandwidth ["silverman"], min_density_bandwidth [0.01], open_ends [True]
                                behaviour model (:class:`~bsel.ope.behaviour.BehaviourModel`).
clip_eps [0.2], include_biases [False], max_log_ratio [20.0], max_ratio [None]
                                GN*/SNIP* (:class:`~bsel.ope.gradient.GradientProxy`).
ci_level [0.95], block_length [1]
                                bootstrap (percentile interval; block_length > 1: circular block bootstrap).
support_tol [1e-6]              IPW/SNIPW coverage: rows whose logged bin gets at least this mass.
include_hvac_off [None]         rows of ``data`` whose air loop was off: None uses ``data`` as given (``to_arrays``
                                leaves them out unless asked to keep them, so they are excluded by default and a
                                caller's ``to_arrays(..., include_hvac_off=True)`` is honoured); False drops any
                                that are there; True keeps them.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import pandas as pd
import torch
from scipy.special import log_ndtr

from bsel.objective import DEFAULT_OBJECTIVE
from bsel.ope.base import (
    DIAGNOSTIC_COLUMNS,
    OPEResult,
    bootstrap_counts,
    diagnostics_frame,
    effective_sample_size,
    percentile_interval,
    ranks,
)
from bsel.ope.behaviour import BehaviourModel, pre_squash_edges
from bsel.ope.floor import check_action_floor, floor_bins
from bsel.ope.gradient import GradientProxy, GradientScores, actor_means
from bsel.ope.ipw import check_no_support, estimate_from_sums, weighted_estimate, weighted_sums
from bsel.ope.kernel import KernelizedIPW, gaussian_kernel_log_weights
from bsel.ope.methods import METHODS, canonical_method
from bsel.ope.rewards import canonical_reward, compute_rewards
from bsel.policies.bank import PolicyBank
from bsel.spaces import to_action

__all__ = [
    "DEFAULT_OPTIONS",
    "METHODS",
    "OPEResult",
    "bin_log_mass",
    "canonical_method",
    "rank_zone",
    "rank_zones",
    "score_methods",
    "score_policies",
]

#: Smallest block of policies scored by a thread of its own (smaller banks are scored by the calling thread).
MIN_BLOCK_POLICIES = 32

VALUE_METHODS = ("ipw", "snipw", "gk")

#: Every option of :func:`score_policies` and its default.
DEFAULT_OPTIONS: dict[str, Any] = {
    "bandwidth": 0.3,
    "behaviour": "density",
    "self_normalized": True,
    "no_support": "min",
    "smoothing": 1.0,
    "prior": "marginal",
    "max_action_bins": 100,
    "max_state_bins": 5,
    "state_dims": None,
    "density_bandwidth": "silverman",
    "min_density_bandwidth": 0.01,
    "open_ends": True,
    "clip_eps": 0.2,
    "include_biases": False,
    "max_log_ratio": 20.0,
    "max_ratio": None,
    "ci_level": 0.95,
    "block_length": 1,
    "support_tol": 1e-6,
    "include_hvac_off": None,
}
_BEHAVIOUR_KEYS = (
    "smoothing",
    "prior",
    "max_action_bins",
    "max_state_bins",
    "state_dims",
    "density_bandwidth",
    "min_density_bandwidth",
    "open_ends",
)


def bin_log_mass(mu: np.ndarray, sigma: np.ndarray, x_lo: np.ndarray, x_hi: np.ndarray) -> np.ndarray:
    """``log(Phi((x_hi - mu) / sigma) - Phi((x_lo - mu) / sigma))``, ``[P, N]``, stable in both tails.

    Parameters
    ----------
    mu : ``[P, N]`` pre-squash means; sigma : ``[P]`` pre-squash standard deviations.
    x_lo, x_hi : ``[N]`` bin edges in pre-squash space (``-inf`` / ``+inf`` allowed), ``x_lo <= x_hi``.

    Returns ``-inf`` for a zero-width bin (e.g. one entirely below the action range).
    """
    mu = np.asarray(mu, dtype=float)
    s = np.asarray(sigma, dtype=float)[:, None]
    x_lo, x_hi = np.asarray(x_lo, dtype=float), np.asarray(x_hi, dtype=float)
    # Columns by their edges (the same for every policy). Where both edges are open the mass is 1 (log 0) and where
    # only the lower one is, log Phi(b): exactly what the general form below gives there, without its work.
    both = (x_lo == -np.inf) & (x_hi == np.inf)
    lower = (x_lo == -np.inf) & ~both
    if not (both.any() or lower.any()):
        return _bin_log_mass(mu, s, x_lo, x_hi)
    out = np.empty(np.broadcast_shapes(mu.shape, (len(s), len(x_lo))))
    out[:, both] = np.where(np.isfinite(mu[:, both]), 0.0, -np.inf)
    if lower.any():
        lh = x_hi[lower]
        mu_l = mu[:, lower]
        with np.errstate(invalid="ignore"):
            l_hi = log_ndtr((lh[None, :] - mu_l) / s)
        zero = (lh[None, :] <= -np.inf) | ~np.isfinite(mu_l) | np.isnan(l_hi) | (l_hi == -np.inf)
        out[:, lower] = np.where(zero, -np.inf, l_hi)
    rest = ~(both | lower)
    if rest.any():
        out[:, rest] = _bin_log_mass(mu[:, rest], s, x_lo[rest], x_hi[rest])
    return out


def _bin_log_mass(mu: np.ndarray, s: np.ndarray, x_lo: np.ndarray, x_hi: np.ndarray) -> np.ndarray:
    """The general form of :func:`bin_log_mass` (``s`` is ``sigma[:, None]``)."""
    a = (x_lo[None, :] - mu) / s
    b = (x_hi[None, :] - mu) / s
    upper = a > 0  # both in the upper tail: use the reflected form Phi(-a) - Phi(-b)
    hi_term = np.where(upper, -a, b)
    lo_term = np.where(upper, -b, a)
    l_hi, l_lo = log_ndtr(hi_term), log_ndtr(lo_term)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = l_lo - l_hi  # <= 0
        log1mexp = np.where(z > -0.6931471805599453, np.log(-np.expm1(z)), np.log1p(-np.exp(z)))
        out = l_hi + log1mexp
    zero = (x_hi[None, :] <= x_lo[None, :]) | np.isnan(out) | (l_hi == -np.inf)
    return np.where(zero, -np.inf, out)


def _filter_rows(data, include_hvac_off: bool | None):
    """``(states, actions, keep_mask, rows_excluded)`` of a ZoneArrays-like ``data`` (see option
    ``include_hvac_off``); ``rows_excluded`` counts those :func:`~bsel.logs.loader.to_arrays` left out too."""
    states = np.asarray(data.states, dtype=np.float64)
    actions = np.asarray(data.actions, dtype=np.float64)
    n = len(actions)
    hvac_on = np.asarray(getattr(data, "hvac_on", np.ones(n, bool)), dtype=bool)
    excluded_before = int(getattr(data, "n_excluded", 0) or 0)
    keep = hvac_on if include_hvac_off is False else np.ones(n, bool)
    return states[keep], actions[keep], keep, excluded_before + int((~keep).sum())


class _ZoneContext:
    """Shared, lazily computed pieces for scoring one bank on one zone's rows."""

    def __init__(
        self,
        bank: PolicyBank,
        data,
        reward: str,
        random_state,
        n_bootstrap: int,
        options,
        methods,
        credit=None,
        action_floor=None,
    ):
        if not isinstance(bank, PolicyBank):
            raise TypeError(f"bank must be a PolicyBank, got {type(bank).__name__}")
        unknown = sorted(set(options) - set(DEFAULT_OPTIONS))
        if unknown:
            raise TypeError(f"unknown OPE option(s) {unknown}; valid options: {sorted(DEFAULT_OPTIONS)}")
        self.opts = {**DEFAULT_OPTIONS, **options}
        if isinstance(n_bootstrap, bool) or not isinstance(n_bootstrap, int | np.integer) or n_bootstrap < 0:
            raise ValueError(f"n_bootstrap must be an int >= 0, got {n_bootstrap!r}")
        level = self.opts["ci_level"]
        if not (isinstance(level, int | float) and 0 < level < 1):
            raise ValueError(f"ci_level must be in (0, 1), got {level!r}")
        self.bank = bank
        self.reward = canonical_reward(reward)
        self.random_state = random_state
        self.n_bootstrap = n_bootstrap
        self.zone = str(getattr(data, "zone", ""))
        inc = self.opts["include_hvac_off"]
        if inc is not None and not isinstance(inc, bool | np.bool_):
            raise ValueError(f"include_hvac_off must be None, True or False, got {inc!r}")
        states, actions, keep, n_excl = _filter_rows(data, inc)
        floor = check_action_floor(action_floor, len(keep), self.zone)
        #: ``[N]`` floor of the clipped policy on the rows used, or None (the policies as they are)
        self.floor = None if floor is None else floor[keep]
        self.states, self.actions = states, actions
        self.rewards = compute_rewards(data, self.reward, credit=credit)[keep]
        self.rows_excluded = n_excl
        self.n = len(actions)
        if self.n == 0:
            raise ValueError(
                f"zone {self.zone!r} has no logged rows to evaluate on ({n_excl} excluded because the air loop was off)"
            )
        if states.ndim != 2 or states.shape[1] != 6:
            raise ValueError(f"data.states must be [N, 6], got {states.shape}")
        self.methods = methods
        self._behaviour: BehaviourModel | None = None
        self._log_q: np.ndarray | None = None
        self._counts: np.ndarray | None = None
        self._reset_bank_pieces()

    def _reset_bank_pieces(self) -> None:
        self._mu: np.ndarray | None = None
        self._grad: GradientScores | None = None
        self._grad_ess: tuple[np.ndarray, np.ndarray] | None = None
        self._binned_lw: tuple[np.ndarray, np.ndarray] | None = None
        self._binned_est: dict[str, Any] | None = None

    def for_bank(self, bank: PolicyBank) -> _ZoneContext:
        """The same zone with another bank (a block of this one's policies): the zone-level pieces computed so far
        (behaviour model, ``log q``, bootstrap counts) are shared, the per-policy ones start empty."""
        other = copy.copy(self)
        other.bank = bank
        other._reset_bank_pieces()
        return other

    def prepare(self) -> None:
        """Compute the zone-level pieces the methods need (before blocks of policies share them)."""
        _ = self.behaviour
        if any(m in ("gk", "gn", "snip") for m in self.methods):
            _ = self.log_q
        if self.n_bootstrap > 0 and any(m in VALUE_METHODS for m in self.methods):
            _ = self.counts

    # -- shared pieces ---------------------------------------------------------------------------------------
    @property
    def behaviour(self) -> BehaviourModel:
        if self._behaviour is None:
            kw = {k: self.opts[k] for k in _BEHAVIOUR_KEYS}
            self._behaviour = BehaviourModel(**kw).fit(self.states, self.actions)
        return self._behaviour

    @property
    def log_q(self) -> np.ndarray:
        """``log q(a_t|s_t)`` [N]; zeros with behaviour="thesis"."""
        if self._log_q is None:
            beh = self.opts["behaviour"]
            if beh == "thesis":
                self._log_q = np.zeros(self.n)
            elif beh == "density":
                self._log_q = self.behaviour.log_density(self.states, self.actions)
            else:
                raise ValueError(f"behaviour must be 'density' or 'thesis', got {beh!r}")
        return self._log_q

    @property
    def grad(self) -> GradientScores:
        if self._grad is None:
            proxy = GradientProxy(
                clip_eps=self.opts["clip_eps"],
                include_biases=self.opts["include_biases"],
                max_log_ratio=self.opts["max_log_ratio"],
                max_ratio=self.opts["max_ratio"],
            )
            self._grad = proxy.score(
                self.bank, self.states, self.actions, self.rewards, self.log_q, action_floor=self.floor
            )
        return self._grad

    @property
    def mu(self) -> np.ndarray:
        """Pre-squash means ``[P, N]`` float64 of the value estimators, from one actor pass.

        Taken from the gradient pass when GN* or SNIP* are scored too, else from :func:`~bsel.ope.gradient.actor_means`,
        the same actor forward bit for bit (``tests/ope/test_gradient.py``), so a method scores the same alone
        (:func:`score_policies`) as next to others (:func:`score_methods`)."""
        if self._mu is None and any(m in ("gn", "snip") for m in self.methods):
            self._mu = self.grad.mean_pre_action
        if self._mu is None:
            self._mu = actor_means(self.bank, self.states)
        return self._mu

    @property
    def counts(self) -> np.ndarray:
        if self._counts is None:
            self._counts = bootstrap_counts(self.n, self.n_bootstrap, self.random_state, self.opts["block_length"])
        return self._counts

    def _interval(self, boot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return percentile_interval(boot, float(self.opts["ci_level"]))

    # -- methods ---------------------------------------------------------------------------------------------
    @property
    def binned_log_weights(self) -> tuple[np.ndarray, np.ndarray]:
        """``(log w [P, N], log pi_e(bin) [P, N])`` of IPW/SNIPW, computed once per zone."""
        if self._binned_lw is None:
            beh = self.behaviour
            k = beh.action_bin_of_row_
            sigma = self.bank.std.detach().double().numpy()
            clipped = self.bank.clipped.numpy()
            open_ends = bool(self.opts["open_ends"])
            log_pe = np.empty_like(self.mu)
            for flag in np.unique(clipped):  # the edges in each action map's pre-action space
                xe = pre_squash_edges(beh.action_edges_, open_ends=open_ends, clipped=bool(flag))
                x_lo, x_hi = xe[k], xe[k + 1]
                if self.floor is not None:
                    # The clipped policy: the mass below the floor sits on the floor's bin (from -inf to its
                    # upper edge); a bin wholly below the floor gets none (zero width at -inf).
                    kf = floor_bins(self.floor, beh.action_edges_, open_ends)
                    below = k < kf
                    x_lo = np.where((k == kf) | below, -np.inf, x_lo)
                    x_hi = np.where(below, -np.inf, x_hi)
                rows = clipped == flag
                log_pe[rows] = bin_log_mass(self.mu[rows], sigma[rows], x_lo, x_hi)
            log_pb = np.log(beh.prob(self.states, self.actions))
            self._binned_lw = (log_pe - log_pb[None, :], log_pe)
        return self._binned_lw

    def _weighted(self, log_w: np.ndarray, self_normalized: bool) -> tuple[np.ndarray, dict]:
        est = weighted_estimate(
            self.rewards,
            log_w,
            self_normalized=self_normalized,
            no_support=self.opts["no_support"],
            counts=self.counts if self.n_bootstrap > 0 else None,
        )
        return self._from_estimate(est)

    def _from_estimate(self, est: dict) -> tuple[np.ndarray, dict]:
        if est["boot"] is None:
            lo = hi = None
        else:
            lo, hi = self._interval(est["boot"])
        return est["value"], dict(ess=est["ess"], max_weight_share=est["max_weight_share"], ci_low=lo, ci_high=hi)

    def _binned(self, method: str):
        if method == "snipw":
            check_no_support(self.opts["no_support"])
        log_w, log_pe = self.binned_log_weights
        if self._binned_est is None:
            # One pass over the weights for both IPW and SNIPW (same log-weights): the exponentiated weights,
            # their sums and the bootstrap numerator counts @ (w r).T are shared.
            self._binned_est = {"sums": weighted_sums(self.rewards, log_w, self.counts if self.n_bootstrap else None)}
            self._binned_est["coverage"] = (log_pe >= np.log(float(self.opts["support_tol"]))).mean(1)
        sums = self._binned_est["sums"]
        est = estimate_from_sums(self.rewards, sums, self_normalized=method == "snipw",
                                 no_support=self.opts["no_support"])  # fmt: skip
        scores, diag = self._from_estimate(est)
        diag["coverage"] = self._binned_est["coverage"]
        return scores, diag

    def _kernel(self):
        est = KernelizedIPW(
            self.opts["bandwidth"],
            behaviour=self.opts["behaviour"],
            self_normalized=self.opts["self_normalized"],
            no_support=self.opts["no_support"],
        )
        est._validate()
        a_e = to_action(self.mu, self.bank.clipped.numpy()[:, None] if self.bank.any_clipped else False)
        if self.floor is not None:
            a_e = np.maximum(a_e, self.floor[None, :])  # the clipped policy's deterministic action
        log_q = self.log_q if est.behaviour == "density" else None
        log_w = gaussian_kernel_log_weights(self.actions, a_e, float(est.bandwidth), log_q)
        scores, diag = self._weighted(log_w, bool(est.self_normalized))
        diag["coverage"] = (np.abs(a_e - self.actions[None, :]) <= float(est.bandwidth)).mean(1)
        return scores, diag

    def _gradient(self, method: str):
        g = self.grad
        if self._grad_ess is None:
            self._grad_ess = effective_sample_size(g.log_rho)
        ess, share = self._grad_ess
        scores = g.gn if method == "gn" else g.snip
        return scores, dict(ess=ess, coverage=g.coverage, max_weight_share=share)

    def arrays(self, method: str) -> tuple[np.ndarray, dict]:
        """``(scores [P], diagnostics {name: [P] or None})`` of one method on this context's bank."""
        if method in ("ipw", "snipw"):
            scores, diag = self._binned(method)
        elif method == "gk":
            scores, diag = self._kernel()
        else:
            scores, diag = self._gradient(method)
        return np.asarray(scores, dtype=np.float64), diag

    def result(self, method: str) -> OPEResult:
        return self.record(method, *self.arrays(method))

    def record(self, method: str, scores: np.ndarray, diag: dict) -> OPEResult:
        if not np.all(np.isfinite(scores)):
            bad = np.flatnonzero(~np.isfinite(scores))[:5].tolist()
            raise FloatingPointError(f"{method}: non-finite scores for policies {bad} in zone {self.zone!r}")
        frame = diagnostics_frame(self.bank.ids, self.n, **diag)
        return OPEResult(method=method, scores=scores, diagnostics=frame, info=self.info(method, scores))

    def info(self, method: str, scores: np.ndarray) -> dict[str, Any]:
        out: dict[str, Any] = {
            "method": method,
            "zone": self.zone,
            "reward": self.reward,
            "rows_used": self.n,
            "rows_excluded_hvac_off": self.rows_excluded,
            "n_policies": len(self.bank),
            "random_state": self.random_state,
            "n_bootstrap": self.n_bootstrap if method in VALUE_METHODS else 0,
            "ci_level": self.opts["ci_level"],
            "bandwidth": self.opts["bandwidth"] if method == "gk" else None,
            "behaviour": self.opts["behaviour"] if method in ("gk", "gn", "snip") else "binned",
            "action_floor": _floor_summary(self.floor),
        }
        notes = []
        summ = self.behaviour.summary()
        out.update(summ)
        if summ["deterministic_logs"]:
            notes.append(
                "The logged actions are (nearly) constant: one Freedman-Diaconis action bin. IPW and SNIPW give "
                "every policy the behaviour's mean reward (no information to rank by binned importance "
                "weighting); GK, GN* and SNIP* only see how close each policy's action is to the logged one. "
                "Check ess and coverage; logs with exploration are needed for a reliable ranking."
            )
        if np.all(self.rewards == 0):
            notes.append(f"All rewards ({self.reward}) are zero in this zone: value estimates are all 0.")
        if len(scores) > 1 and np.ptp(scores) == 0:
            notes.append(f"{method}: every policy has the same score; the ranking is a tie.")
        out["notes"] = notes
        out["options"] = dict(self.opts)
        return out


def _floor_summary(floor: np.ndarray | None) -> float | dict[str, float] | None:
    """The floor of ``info["action_floor"]``: None, the floor when it is the same on every row, else its range."""
    if floor is None:
        return None
    lo, hi = float(floor.min()), float(floor.max())
    return lo if lo == hi else {"min": lo, "max": hi}


def _methods_list(methods) -> list[str]:
    if isinstance(methods, str):
        methods = list(METHODS) if methods.strip().lower() == "all" else [methods]
    out: list[str] = []
    for m in methods:
        c = canonical_method(m)
        if c not in out:
            out.append(c)
    if not out:
        raise ValueError("no OPE method given")
    return out


def _n_workers(n_policies: int) -> int:
    """Threads for a bank of ``n_policies``: ``torch.get_num_threads()``, at most one per
    :data:`MIN_BLOCK_POLICIES` policies."""
    return max(1, min(torch.get_num_threads(), n_policies // MIN_BLOCK_POLICIES))


def _one_torch_thread() -> None:
    """Initializer of the scoring threads: one torch (OpenMP, MKL) thread each."""
    torch.set_num_threads(1)


def _score(ctx: _ZoneContext, methods: list[str]) -> dict[str, OPEResult]:
    """Every method's result, the bank split into one block of policies per thread (see "Threads" above)."""
    p = len(ctx.bank)
    workers = _n_workers(p)
    if workers <= 1:
        return {m: ctx.result(m) for m in methods}
    ctx.prepare()
    bounds = np.linspace(0, p, workers + 1).round().astype(int)
    blocks = [ctx.for_bank(ctx.bank.block(lo, hi)) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
    caller_threads = torch.get_num_threads()
    # One torch thread for every block, the caller's setting back when all are done (torch.set_num_threads is
    # process-wide: a block restoring it would give the others several threads each; see rank_zones).
    try:
        with ThreadPoolExecutor(workers, thread_name_prefix="bsel-ope", initializer=_one_torch_thread) as pool:
            parts = list(pool.map(lambda block: {m: block.arrays(m) for m in methods}, blocks))
    finally:
        torch.set_num_threads(caller_threads)
    out = {}
    for m in methods:
        scores = np.concatenate([part[m][0] for part in parts])
        diag = {
            k: None if v is None else np.concatenate([part[m][1][k] for part in parts])
            for k, v in parts[0][m][1].items()
        }
        out[m] = ctx.record(m, scores, diag)
    return out


def score_policies(
    method: str,
    bank: PolicyBank,
    data,
    *,
    reward: str = DEFAULT_OBJECTIVE,
    random_state: int = 0,
    n_bootstrap: int = 200,
    credit: np.ndarray | None = None,
    action_floor: float | np.ndarray | None = None,
    **options,
) -> OPEResult:
    """Score every policy of ``bank`` on one zone's logs with one OPE method (higher = better).

    Parameters
    ----------
    method : one of :data:`METHODS` or an alias (``"gn*"``, ``"snip*"``).
    bank : the P policies (not modified).
    data : :class:`~bsel.logs.loader.ZoneArrays` of one zone (``to_arrays(table, zone)``, which leaves out the
        rows whose air loop was off unless ``include_hvac_off=True``; see the option of the same name).
    reward : an objective name (:data:`bsel.objective.OBJECTIVES`; default :data:`~bsel.objective.DEFAULT_OBJECTIVE`).
    random_state : seed of the bootstrap.
    n_bootstrap : bootstrap resamples for the intervals of IPW/SNIPW/GK (0: no interval).
    credit : ``[N]`` per-row zone credit to score on instead of the zone's share (``None``, the default;
        :func:`bsel.ope.credit.zone_credits`, :func:`bsel.ope.compute_rewards`).
    action_floor : the zone's ventilation floor, a fraction of the maximum air flow, as a number or ``[N]`` per
        row of ``data`` (before the HVAC-off filter): every policy is scored as the clipped policy
        ``max(action, floor)`` the building runs (module docstring, "The clipped policy"). ``None`` (the default):
        the policies as they are.
    **options : see the module docstring (:data:`DEFAULT_OPTIONS`).

    Returns
    -------
    OPEResult with ``scores [P]`` (finite), per-policy ``diagnostics`` and zone-level ``info``.
    """
    m = canonical_method(method)
    ctx = _ZoneContext(bank, data, reward, random_state, n_bootstrap, options, [m], credit, action_floor)
    return _score(ctx, [m])[m]


def score_methods(
    methods: Iterable[str] | str,
    bank: PolicyBank,
    data,
    *,
    reward: str = DEFAULT_OBJECTIVE,
    random_state: int = 0,
    n_bootstrap: int = 200,
    credit: np.ndarray | None = None,
    action_floor: float | np.ndarray | None = None,
    **options,
) -> dict[str, OPEResult]:
    """:func:`score_policies` for several methods at once, sharing the actor pass, the behaviour model, the
    gradients (GN* and SNIP*) and the bootstrap resamples. Keys are the canonical method names."""
    ms = _methods_list(methods)
    ctx = _ZoneContext(bank, data, reward, random_state, n_bootstrap, options, ms, credit, action_floor)
    return _score(ctx, ms)


def rank_zone(methods: Iterable[str] | str, bank: PolicyBank, data, **kw) -> pd.DataFrame:
    """Scores and ranks of every policy by every method on one zone, as a long table.

    Columns: ``zone, policy_index, policy_id, method, score, rank`` (1 = best, unique: tied scores keep the bank's
    order, :func:`~bsel.ope.base.rank_order`), then the diagnostics (``rows_used, ess, ess_fraction, coverage,
    max_weight_share, ci_low, ci_high``). ``methods`` is a sequence of names, one name, or ``"all"``; ``kw`` as for
    :func:`score_methods`.
    """
    results = score_methods(methods, bank, data, **kw)
    res = list(results.values())
    p = len(bank)
    cols: dict[str, Any] = {
        "zone": [r.info["zone"] for r in res for _ in range(p)],
        "policy_index": np.tile(np.arange(p, dtype=np.int64), len(res)),
        "policy_id": [str(i) for i in bank.ids] * len(res),
        "method": [m for m in results for _ in range(p)],
        "score": np.concatenate([r.scores for r in res]),
        "rank": np.concatenate([ranks(r.scores) for r in res]),
    }
    for c in DIAGNOSTIC_COLUMNS[2:]:
        cols[c] = np.concatenate([r.diagnostics[c].to_numpy() for r in res])
    return pd.DataFrame(cols)


def rank_zones(
    methods: Iterable[str] | str, bank: PolicyBank, zones: Iterable, *, workers: int | None = None, **kw
) -> pd.DataFrame:
    """:func:`rank_zone` for several zones, one long table (the zones' tables in the order given).

    Parameters
    ----------
    methods, bank, kw : as for :func:`rank_zone`.
    zones : ZoneArrays-like records, one per zone (``to_arrays(table, zone)``).
    workers : threads, each scoring whole zones with one torch thread (default ``torch.get_num_threads()``;
        1 scores the zones one after the other in the calling thread, each with the caller's torch threads).
    action_floor (in ``kw``) : as for :func:`score_policies` (a number for every zone), or a mapping zone -> floor
        (a number, ``[N]`` or None; a zone it lacks is not clipped).

    Every zone gets exactly what ``rank_zone`` gives it with ``torch.set_num_threads(1)``, whatever ``workers``
    (``tests/ope/test_api.py``).
    """
    zones = list(zones)
    floors = kw.pop("action_floor", None)

    def one(data) -> pd.DataFrame:
        floor = floors.get(str(getattr(data, "zone", ""))) if isinstance(floors, Mapping) else floors
        return rank_zone(methods, bank, data, action_floor=floor, **kw)

    n_workers = torch.get_num_threads() if workers is None else int(workers)
    if n_workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers!r}")
    n_workers = min(n_workers, len(zones))
    if n_workers <= 1:
        frames = [one(z) for z in zones]
    else:
        caller_threads = torch.get_num_threads()
        # Each worker takes one torch thread once, when it starts, and the caller's setting comes back only when
        # all are done: torch.set_num_threads is process-wide, so a worker restoring it after each zone would give
        # the other workers' products several threads each (oversubscribed cores).
        try:
            pool = ThreadPoolExecutor(n_workers, thread_name_prefix="bsel-ope-zone", initializer=_one_torch_thread)
            with pool:
                frames = list(pool.map(one, zones))
        finally:
            torch.set_num_threads(caller_threads)
    if not frames:
        raise ValueError("rank_zones needs at least one zone")
    return pd.concat(frames, ignore_index=True)
