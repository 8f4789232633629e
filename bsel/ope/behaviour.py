"""The behaviour policy estimated from the logs (METHOD.md 3): binned probabilities and a density.

Two quantities are estimated from the logged ``(state, action)`` pairs of one zone:

``pi_b(bin(a) | cell(s))`` (IPW, SNIPW)
    Actions are binned with Freedman-Diaconis edges (:func:`freedman_diaconis_edges`, identical to
    ``np.histogram_bin_edges(actions, "fd")``). States are discretised per variable with Freedman-Diaconis edges too,
    at most ``max_state_bins`` bins per variable (FD is a 1-d rule; six uncapped FD-binned variables would give
    almost one cell per logged row); a variable with at most ``max_state_bins`` distinct values (``occupied``) gets
    one bin per value instead (its IQR is often 0, which FD turns into a single bin). A *cell* is the combination
    of the bin indices. The probability is the
    **conditional** frequency of the action bin within the state cell (the published code used the joint
    frequency ``count[s][a] / total``, which is not a probability given ``s``), smoothed with ``smoothing``
    pseudo-counts spread like the zone's marginal action-bin frequencies::

        pi_b(k | c) = (n[c, k] + alpha * m[k]) / (n[c] + alpha),   m[k] = n[k] / N

    so each row of the table sums to 1 over the action bins, and a cell seen once is pulled towards the marginal
    instead of claiming probability 1 for what happened once (``prior="uniform"`` uses ``m[k] = 1 / K``).

``q(a | s)`` (GK, GN*, SNIP*), a density in 1/action units
    A Gaussian kernel density estimate of the actions logged in the state cell, shrunk towards the KDE of all the
    zone's actions with the same pseudo-count::

        q(a | c) = (n[c] * KDE_c(a) + alpha * KDE_all(a)) / (n[c] + alpha)

    One bandwidth for all cells (Silverman's rule on all logged actions, more stable than one per cell), never
    below ``min_density_bandwidth`` [0.01, the resolution at which BMS trend logs record the fraction].

Nearly deterministic logs (the default controller: one constant per zone while the air loop runs): the action has
one FD bin (zero IQR), so ``pi_b = 1`` on it; the density is the floor-bandwidth kernel at its centre,
``phi(0) / 0.01 ~ 40`` per action unit, the same on every row. Nothing is divided by zero; what the estimators can
and cannot say in that case is documented in :mod:`bsel.ope.api`.
"""

from __future__ import annotations

import math

import numpy as np

from bsel.ope.base import check_1d, check_states
from bsel.spaces import ACTION_HIGH, ACTION_LOW, ACTION_SPAN

__all__ = ["BehaviourModel", "bin_index", "freedman_diaconis_edges", "pre_squash_edges"]

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def freedman_diaconis_edges(x, max_bins: int | None = None) -> np.ndarray:
    """Freedman-Diaconis bin edges of ``x``; equal to ``np.histogram_bin_edges(x, "fd")`` up to ``max_bins``.

    Width ``2 * IQR * n**(-1/3)`` over ``[min(x), max(x)]``; one bin if the IQR is zero; ``[x - 0.5, x + 0.5]``
    if all values are equal (numpy's conventions). With ``max_bins`` the number of equal-width bins is capped.

    Parameters
    ----------
    x : array ``[n]``, finite, n >= 1.
    max_bins : int, optional
        Cap on the number of bins (a tiny IQR next to a wide range would otherwise give millions).

    Returns
    -------
    float64 array ``[n_bins + 1]``, increasing.
    """
    x = check_1d(x, "x")
    if x.size == 0:
        raise ValueError("freedman_diaconis_edges needs at least one value")
    if max_bins is not None and int(max_bins) < 1:
        raise ValueError(f"max_bins must be >= 1, got {max_bins!r}")
    first, last = float(x.min()), float(x.max())
    if first == last:
        first, last = first - 0.5, last + 0.5
    q75, q25 = np.percentile(x, [75, 25])
    width = 2.0 * (q75 - q25) * x.size ** (-1.0 / 3.0)
    n_bins = int(np.ceil((last - first) / width)) if width else 1
    if max_bins is not None:
        n_bins = min(n_bins, int(max_bins))
    return np.linspace(first, last, n_bins + 1)


def bin_index(x, edges: np.ndarray) -> np.ndarray:
    """Bin of each value, ``[n]`` int64 in ``[0, len(edges) - 2]``.

    numpy's histogram convention (bins ``[e_k, e_k+1)``, the last one closed); values outside the edges fall in the
    first or last bin (the outer bins are open-ended, see :func:`pre_squash_edges`).
    """
    x = np.asarray(x, dtype=float)
    k = np.searchsorted(edges, x, side="right") - 1
    return np.clip(k, 0, len(edges) - 2).astype(np.int64)


def pre_squash_edges(edges: np.ndarray, open_ends: bool = True, clipped: bool = False) -> np.ndarray:
    """Action-bin edges mapped to the pre-action space of the policies' Gaussians, ``[K + 1]``.

    For the ``sigmoid`` map ``x = logit((e - 0.1) / 0.9)`` exactly (no clipping), for the ``clip`` map (``clipped``)
    ``x = 2 (e - 0.1) / 0.9 - 1``; under both an edge at or below 0.1 maps to ``-inf`` and one at or above 1 to
    ``+inf``, so the mass of a bin below the action range is exactly 0, and the first bin of the range holds the
    clipped Gaussian's mass on the bound. With ``open_ends`` the first edge is ``-inf`` and the last ``+inf``: the K
    bins partition the whole action range and a policy's masses sum to 1 over them, as the behaviour probabilities
    do.
    """
    e = np.asarray(edges, dtype=float)
    u = (e - ACTION_LOW) / ACTION_SPAN
    if clipped:
        x = 2.0 * u - 1.0
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            x = np.log(u) - np.log1p(-u)
    x = np.where(e <= ACTION_LOW, -np.inf, np.where(e >= ACTION_HIGH, np.inf, x))
    if open_ends:
        x[0], x[-1] = -np.inf, np.inf
    return x


def _state_edges(x: np.ndarray, max_bins: int | None) -> np.ndarray:
    """Edges of one state variable: one bin per value if it takes at most ``max_bins`` distinct values (e.g.
    ``occupied``, where FD collapses to one bin when most rows share a value), else Freedman-Diaconis."""
    u = np.unique(x)
    if max_bins is not None and len(u) <= max_bins:
        mid = (u[:-1] + u[1:]) / 2
        return np.r_[u[0] - 0.5, mid, u[-1] + 0.5]
    return freedman_diaconis_edges(x, max_bins)


def _logsumexp(x: np.ndarray) -> np.ndarray:
    """Row-wise log-sum-exp of ``[n, m]``; ``-inf`` for a row of ``-inf``."""
    m = x.max(1)
    safe = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        return safe + np.log(np.exp(x - safe[:, None]).sum(1))


def _silverman(x: np.ndarray) -> float:
    n = x.size
    if n < 2:
        return 0.0
    sd = float(np.std(x, ddof=1))
    q75, q25 = np.percentile(x, [75, 25])
    spread = min(sd, (q75 - q25) / 1.34) if q75 > q25 else sd
    return 0.9 * spread * n ** (-0.2)


class BehaviourModel:
    """Estimate of the logging (behaviour) policy of one zone, fitted on its logged states and actions.

    Parameters
    ----------
    max_action_bins : int or None, default 100
        Cap on the number of Freedman-Diaconis action bins.
    max_state_bins : int or None, default 5
        Cap on the Freedman-Diaconis bins of each state variable.
    state_dims : sequence of int or None, default None
        Which state variables (:data:`bsel.spaces.STATE_NAMES` indices) define the state cell; all six if None.
    smoothing : float, default 1.0
        Pseudo-count ``alpha`` of the shrinkage towards the zone's marginal (0: raw conditional frequencies).
    prior : {"marginal", "uniform"}, default "marginal"
        Where the pseudo-counts of the binned probabilities go.
    density_bandwidth : "silverman" or float, default "silverman"
        Bandwidth of the action KDE, in action units.
    min_density_bandwidth : float, default 0.01
        Floor of the KDE bandwidth (action units); keeps the density finite on deterministic logs.
    open_ends : bool, default True
        Treat the outermost action bins as extending to the ends of the action range.

    Attributes
    ----------
    action_edges_ : ``[K + 1]`` action-bin edges (Freedman-Diaconis).
    state_edges_ : list of arrays, the edges of each variable in ``state_dims``.
    cells_ : ``[C, len(state_dims)]`` the distinct state cells seen in the logs (bin indices).
    counts_ : ``[C, K]`` logged rows per (cell, action bin).
    marginal_ : ``[K]`` marginal action-bin frequencies.
    table_ : ``[C, K]`` smoothed conditional probabilities, each row sums to 1.
    cell_of_row_ : ``[N]`` cell index of every fitted row; ``action_bin_of_row_`` : ``[N]`` its action bin.
    bandwidth_ : the KDE bandwidth used.
    n_rows_ : N.
    """

    def __init__(
        self,
        *,
        max_action_bins: int | None = 100,
        max_state_bins: int | None = 5,
        state_dims=None,
        smoothing: float = 1.0,
        prior: str = "marginal",
        density_bandwidth: str | float = "silverman",
        min_density_bandwidth: float = 0.01,
        open_ends: bool = True,
    ):
        self.max_action_bins = max_action_bins
        self.max_state_bins = max_state_bins
        self.state_dims = state_dims
        self.smoothing = smoothing
        self.prior = prior
        self.density_bandwidth = density_bandwidth
        self.min_density_bandwidth = min_density_bandwidth
        self.open_ends = open_ends

    def __repr__(self) -> str:
        keys = ("max_action_bins", "max_state_bins", "state_dims", "smoothing", "prior", "density_bandwidth")
        return "BehaviourModel(" + ", ".join(f"{k}={getattr(self, k)!r}" for k in keys) + ")"

    # -- fitting ---------------------------------------------------------------------------------------------
    def _validate(self, n_state_vars: int) -> list[int]:
        if not (isinstance(self.smoothing, int | float) and self.smoothing >= 0 and math.isfinite(self.smoothing)):
            raise ValueError(f"smoothing must be a finite number >= 0, got {self.smoothing!r}")
        if self.prior not in ("marginal", "uniform"):
            raise ValueError(f"prior must be 'marginal' or 'uniform', got {self.prior!r}")
        if not (self.min_density_bandwidth > 0):
            raise ValueError(f"min_density_bandwidth must be > 0, got {self.min_density_bandwidth!r}")
        if self.density_bandwidth != "silverman" and not (
            isinstance(self.density_bandwidth, int | float) and self.density_bandwidth > 0
        ):
            raise ValueError(f"density_bandwidth must be 'silverman' or a number > 0, got {self.density_bandwidth!r}")
        for name in ("max_action_bins", "max_state_bins"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, int | np.integer) or v < 1):
                raise ValueError(f"{name} must be None or an int >= 1, got {v!r}")
        dims = list(range(n_state_vars)) if self.state_dims is None else [int(d) for d in self.state_dims]
        if any(d < 0 or d >= n_state_vars for d in dims) or len(set(dims)) != len(dims):
            raise ValueError(f"state_dims must be distinct indices in [0, {n_state_vars}), got {self.state_dims!r}")
        return dims

    def fit(self, states, actions) -> BehaviourModel:
        """Estimate the binned probabilities and the density from ``states [N, d]`` and ``actions [N]``."""
        states = check_states(states)
        actions = check_1d(actions, "actions")
        if len(actions) != len(states):
            raise ValueError(f"{len(states)} states but {len(actions)} actions")
        if len(actions) == 0:
            raise ValueError("BehaviourModel.fit needs at least one logged row")
        dims = self._validate(states.shape[1])
        self.state_dims_ = dims
        self.n_rows_ = n = len(actions)
        self.action_edges_ = freedman_diaconis_edges(actions, self.max_action_bins)
        k = len(self.action_edges_) - 1
        abin = bin_index(actions, self.action_edges_)
        self.state_edges_ = [_state_edges(states[:, d], self.max_state_bins) for d in dims]
        sbins = self._state_bins(states)
        self.cells_, cell = np.unique(sbins, axis=0, return_inverse=True)
        cell = cell.reshape(-1)
        c = len(self.cells_)
        counts = np.zeros((c, k))
        np.add.at(counts, (cell, abin), 1.0)
        self.counts_ = counts
        self.marginal_ = counts.sum(0) / n
        self.table_ = self._smoothed(counts)
        self.cell_of_row_ = cell
        self.action_bin_of_row_ = abin
        self._actions = actions.copy()
        if self.density_bandwidth == "silverman":
            bw = _silverman(actions)
        else:
            bw = float(self.density_bandwidth)
        self.bandwidth_ = max(bw, float(self.min_density_bandwidth))
        return self

    def _state_bins(self, states: np.ndarray) -> np.ndarray:
        cols = [bin_index(states[:, d], e) for d, e in zip(self.state_dims_, self.state_edges_, strict=True)]
        return np.stack(cols, axis=1) if cols else np.zeros((len(states), 0), np.int64)

    def _prior(self) -> np.ndarray:
        k = len(self.action_edges_) - 1
        return self.marginal_ if self.prior == "marginal" else np.full(k, 1.0 / k)

    def _smoothed(self, counts: np.ndarray) -> np.ndarray:
        alpha = float(self.smoothing)
        n_c = counts.sum(1, keepdims=True)
        num = counts + alpha * self._prior()[None, :]
        den = n_c + alpha
        out = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
        # A cell with no rows and no smoothing cannot occur in the fitted table; guard anyway.
        empty = den[:, 0] <= 0
        if empty.any():
            out[empty] = self._prior()
        return out

    def _check_fitted(self) -> None:
        if not hasattr(self, "table_"):
            raise RuntimeError("BehaviourModel is not fitted: call fit(states, actions) first")

    # -- queries ---------------------------------------------------------------------------------------------
    @property
    def n_action_bins_(self) -> int:
        self._check_fitted()
        return len(self.action_edges_) - 1

    def cells(self, states) -> np.ndarray:
        """Index into :attr:`cells_` of each state's cell, ``[N]``; -1 for a cell not seen in the logs."""
        self._check_fitted()
        sb = self._state_bins(check_states(states))
        if len(self.cells_) == 0:
            return np.full(len(sb), -1, np.int64)
        # cells_ is sorted lexicographically (np.unique): locate rows by a structured view.
        dt = np.dtype([(f"f{i}", np.int64) for i in range(sb.shape[1])])
        ref = np.ascontiguousarray(self.cells_.astype(np.int64)).view(dt).reshape(-1)
        q = np.ascontiguousarray(sb.astype(np.int64)).view(dt).reshape(-1)
        pos = np.clip(np.searchsorted(ref, q), 0, len(ref) - 1)
        return np.where(ref[pos] == q, pos, -1).astype(np.int64)

    def action_bins(self, actions) -> np.ndarray:
        """Action bin of each action, ``[N]``."""
        self._check_fitted()
        return bin_index(check_1d(actions, "actions"), self.action_edges_)

    def predict_proba(self, states) -> np.ndarray:
        """``pi_b(. | s)`` over the action bins, ``[N, K]``; rows sum to 1 (unseen cells: the prior)."""
        cell = self.cells(states)
        out = np.empty((len(cell), self.n_action_bins_))
        seen = cell >= 0
        out[seen] = self.table_[cell[seen]]
        out[~seen] = self._prior()
        return out

    def prob(self, states, actions) -> np.ndarray:
        """``pi_b(bin(a_t) | cell(s_t))`` of each row, ``[N]``, in (0, 1] where ``smoothing > 0``."""
        p = self.predict_proba(states)
        return p[np.arange(len(p)), self.action_bins(actions)]

    def log_density(self, states, actions) -> np.ndarray:
        """``log q(a_t | s_t)`` of each row, ``[N]`` (density in 1/action units), always finite."""
        self._check_fitted()
        states = check_states(states)
        actions = check_1d(actions, "actions")
        cell = self.cells(states)
        ref, ref_cell, b = self._actions, self.cell_of_row_, self.bandwidth_
        alpha = float(self.smoothing)
        n_cell = np.bincount(ref_cell, minlength=len(self.cells_)).astype(float)
        out = np.empty(len(actions))
        chunk = max(1, 4_000_000 // max(len(ref), 1))
        for lo in range(0, len(actions), chunk):
            a, c = actions[lo : lo + chunk], cell[lo : lo + chunk]
            # Log kernel values, then log-sum-exp over all rows and over the rows of the same cell (no underflow).
            lk = -0.5 * ((a[:, None] - ref[None, :]) / b) ** 2
            same = ref_cell[None, :] == c[:, None]
            log_all = _logsumexp(lk) - math.log(len(ref))  # log KDE_all * b * sqrt(2 pi)
            nc = np.where(c >= 0, n_cell[np.clip(c, 0, None)], 0.0)
            with np.errstate(divide="ignore"):
                log_sum_cell = _logsumexp(np.where(same, lk, -np.inf))  # -inf for an unseen cell
                if alpha > 0:
                    # (n_c * KDE_c + alpha * KDE_all) / (n_c + alpha), with n_c * KDE_c = the within-cell sum
                    log_mix = np.logaddexp(log_sum_cell, math.log(alpha) + log_all) - np.log(nc + alpha)
                else:  # no shrinkage: within the cell only; an unseen cell falls back to the pooled KDE
                    log_mix = np.where(nc > 0, log_sum_cell - np.log(np.maximum(nc, 1.0)), log_all)
            out[lo : lo + chunk] = log_mix - math.log(b) - _LOG_SQRT_2PI
        return out

    def density(self, states, actions) -> np.ndarray:
        """``q(a_t | s_t)`` of each row, ``[N]`` (1/action units)."""
        return np.exp(self.log_density(states, actions))

    def summary(self) -> dict:
        """Counts for diagnostics: bins, cells, bandwidth, whether the logged actions are (nearly) constant."""
        self._check_fitted()
        return {
            "bins": self.n_action_bins_,
            "action_edges": self.action_edges_.tolist(),
            "state_cells": int(len(self.cells_)),
            "state_bins_per_variable": [len(e) - 1 for e in self.state_edges_],
            "behaviour_bandwidth": self.bandwidth_,
            "deterministic_logs": bool(self.n_action_bins_ == 1 or np.ptp(self._actions) < 1e-9),
        }
