"""What every OPE method shares: the result record, input checks, weight diagnostics, the bootstrap.

Importance weights are handled as **log-weights** ``[P, N]`` (P policies, N logged rows) wherever they are
combined, so that a policy whose weights all underflow in linear space still gets a finite, meaningful estimate
(the self-normalised estimators are ratios, invariant to a common factor; see :func:`scaled_weights`).

Bootstrap (:func:`bootstrap_counts`): the row indices are resampled **once** per zone, ``[B, N]``, and turned into
a count matrix ``C [B, N]`` (how often each row is drawn in each resample); every value estimator is linear in
the rows (or a ratio of two linear forms), so the B bootstrap estimates of all P policies are one or two GEMMs
``C @ x.T``, and all policies and estimators of the zone are compared on the same resamples. Resampling is iid
over rows by default; ``block_length > 1`` draws circular blocks of consecutive rows, which respects the serial
correlation of 15-minute building data (iid intervals are too narrow for it). Percentile intervals.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "BaseEstimator",
    "DIAGNOSTIC_COLUMNS",
    "OPEResult",
    "bootstrap_counts",
    "check_1d",
    "check_states",
    "effective_sample_size",
    "log_weights_from_probs",
    "percentile_interval",
    "rank_order",
    "ranks",
    "scaled_weights",
]

#: Columns of :attr:`OPEResult.diagnostics`, one row per policy (NaN where a column does not apply).
DIAGNOSTIC_COLUMNS: tuple[str, ...] = (
    "policy_index",
    "policy_id",
    "rows_used",
    "ess",
    "ess_fraction",
    "coverage",
    "max_weight_share",
    "ci_low",
    "ci_high",
)


@dataclass
class OPEResult:
    """Scores of P policies on one zone's logs by one method; a higher score means a better policy.

    Attributes
    ----------
    method : canonical method name (``"ipw"``, ``"snipw"``, ``"gk"``, ``"gn"``, ``"snip"``).
    scores : float64 ``[P]``, finite. IPW/SNIPW/GK: estimated mean reward per logged step (reward units, i.e.
        minus kWh per 15-minute step); GN*/SNIP*: the gradient proxies (dimensionless; higher = better by the
        thesis's convention, see :mod:`bsel.ope.gradient`).
    diagnostics : one row per policy, columns :data:`DIAGNOSTIC_COLUMNS`:
        ``rows_used`` logged rows the estimate used; ``ess`` effective sample size ``(sum w)^2 / sum w^2`` of the
        importance weights; ``ess_fraction`` = ess / rows_used; ``coverage`` share of logged rows the policy
        supports (GK: logged action within ``h`` of the policy's action; IPW/SNIPW: rows whose logged bin gets
        at least ``support_tol`` of the policy's mass; GN*/SNIP*: logged action within 3 standard deviations of
        the policy's pre-squash mean); ``max_weight_share`` the largest single weight over the sum (1: one row
        decides the estimate); ``ci_low``, ``ci_high`` bootstrap percentile interval of the score (value
        estimators only; NaN for GN*/SNIP* or ``n_bootstrap=0``).
    info : zone-level facts: ``zone, reward, rows_used, rows_excluded_hvac_off, bins, bandwidth, n_bootstrap,
        deterministic_logs, notes`` and the method's options.
    """

    method: str
    scores: np.ndarray
    diagnostics: pd.DataFrame
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def policy_ids(self) -> list[str]:
        """Policy ids, in bank order."""
        return self.diagnostics["policy_id"].tolist()

    def __len__(self) -> int:
        return len(self.scores)

    def __repr__(self) -> str:
        return f"OPEResult(method={self.method!r}, n_policies={len(self.scores)}, zone={self.info.get('zone')!r})"


class BaseEstimator:
    """scikit-learn style: hyperparameters are keyword arguments stored unchanged; checked at estimate time."""

    def get_params(self) -> dict[str, Any]:
        """The constructor's keyword arguments, as given."""
        names = [p for p in inspect.signature(type(self).__init__).parameters if p != "self"]
        return {k: getattr(self, k) for k in names}

    def __repr__(self) -> str:
        return f"{type(self).__name__}(" + ", ".join(f"{k}={v!r}" for k, v in self.get_params().items()) + ")"


# -- input checks --------------------------------------------------------------------------------------------
def check_1d(x, name: str) -> np.ndarray:
    """``x`` as a finite float64 vector (raises ``ValueError`` naming it otherwise)."""
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D [N], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values")
    return arr


def check_states(states) -> np.ndarray:
    """``states`` as a finite float64 ``[N, d]`` array."""
    arr = np.asarray(states, dtype=float)
    if arr.ndim != 2:
        raise ValueError(f"states must be 2-D [N, d], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("states contain non-finite values")
    return arr


def check_policy_array(x, n: int, name: str, *, allow_inf: bool = False) -> tuple[np.ndarray, bool]:
    """``x`` (``[N]`` or ``[P, N]``) as float64 ``[P, N]``; also whether it was 1-D."""
    arr = np.asarray(x, dtype=float)
    one = arr.ndim == 1
    if one:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != n:
        raise ValueError(f"{name} must be [N] or [P, N] with N = {n}, got shape {np.shape(x)}")
    bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
    if bad.any():
        raise ValueError(f"{name} contains {'NaN' if allow_inf else 'non-finite'} values")
    return arr, one


def log_weights_from_probs(p_e: np.ndarray, p_b: np.ndarray) -> np.ndarray:
    """``log(p_e / p_b)``, ``[P, N]`` (``-inf`` where ``p_e = 0``); ``p_b`` must be > 0."""
    if np.any(p_e < 0):
        raise ValueError("evaluation probabilities must be >= 0")
    if np.any(p_b <= 0):
        raise ValueError("behaviour probabilities must be > 0 (smooth them; see BehaviourModel(smoothing=...))")
    with np.errstate(divide="ignore"):
        return np.log(p_e) - np.log(p_b)


# -- weights -------------------------------------------------------------------------------------------------
def scaled_weights(log_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(w / max_t w, log max_t w)`` per policy: ``[P, N]`` in [0, 1] and ``[P]`` (``-inf`` if all weights are 0).

    Ratios of weighted sums (self-normalised estimates, ESS, weight shares) are computed from the scaled weights,
    which never overflow and keep at least one entry equal to 1 wherever any weight is positive.
    """
    m = log_w.max(axis=1)
    safe = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(invalid="ignore", over="ignore"):
        w = np.exp(log_w - safe[:, None])
    if np.isfinite(m).all():  # then no row has a NaN or +inf (either would be its max): w is finite already
        return w, m
    return np.nan_to_num(w, nan=0.0, posinf=0.0), m


def effective_sample_size(log_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kish's effective sample size ``(sum w)^2 / sum w^2`` and the largest weight's share ``max w / sum w``.

    From log-weights ``[P, N]``; both ``[P]``; 0 and NaN for a policy whose weights are all 0.
    """
    w, _ = scaled_weights(log_w)
    s1, s2 = w.sum(1), (w * w).sum(1)
    ess = np.divide(s1 * s1, s2, out=np.zeros_like(s1), where=s2 > 0)
    share = np.divide(1.0, s1, out=np.full_like(s1, np.nan), where=s1 > 0)
    return ess, share


# -- bootstrap -----------------------------------------------------------------------------------------------
def bootstrap_counts(n: int, n_bootstrap: int, random_state: int | np.random.Generator | None, block_length: int = 1):
    """How often each of ``n`` rows appears in each of ``n_bootstrap`` resamples, float64 ``[B, n]``.

    Indices ``[B, n]`` are drawn once with ``np.random.default_rng(random_state)`` (iid rows, or circular blocks
    of ``block_length`` consecutive rows) and counted; the same seed gives the same matrix.
    """
    if not isinstance(n_bootstrap, int | np.integer) or n_bootstrap < 0:
        raise ValueError(f"n_bootstrap must be an int >= 0, got {n_bootstrap!r}")
    if not isinstance(block_length, int | np.integer) or block_length < 1:
        raise ValueError(f"block_length must be an int >= 1, got {block_length!r}")
    if random_state is None:
        raise ValueError("random_state must be given explicitly (an int or a numpy Generator)")
    rng = random_state if isinstance(random_state, np.random.Generator) else np.random.default_rng(random_state)
    b = int(n_bootstrap)
    if b == 0 or n == 0:
        return np.zeros((b, n))
    if block_length == 1:
        idx = rng.integers(0, n, size=(b, n))
    else:
        n_blocks = math.ceil(n / block_length)
        starts = rng.integers(0, n, size=(b, n_blocks))
        idx = ((starts[:, :, None] + np.arange(block_length)[None, None, :]) % n).reshape(b, -1)[:, :n]
    flat = (idx + n * np.arange(b)[:, None]).reshape(-1)
    return np.bincount(flat, minlength=b * n).reshape(b, n).astype(np.float64)


def percentile_interval(samples: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """Percentile interval of bootstrap samples ``[B, P]`` at ``level`` (e.g. 0.95); two ``[P]`` arrays."""
    if not 0 < level < 1:
        raise ValueError(f"ci_level must be in (0, 1), got {level!r}")
    if samples.shape[0] == 0:
        nan = np.full(samples.shape[1], np.nan)
        return nan, nan.copy()
    tail = 100 * (1 - level) / 2
    lo, hi = np.percentile(samples, [tail, 100 - tail], axis=0)
    return lo, hi


def diagnostics_frame(
    policy_ids,
    rows_used: int,
    ess=None,
    coverage=None,
    max_weight_share=None,
    ci_low=None,
    ci_high=None,
) -> pd.DataFrame:
    """The per-policy diagnostics table (:data:`DIAGNOSTIC_COLUMNS`); missing columns are NaN."""
    p = len(policy_ids)

    def col(x):
        return np.full(p, np.nan) if x is None else np.asarray(x, dtype=float).reshape(p)

    ess_a = col(ess)
    return pd.DataFrame(
        {
            "policy_index": np.arange(p, dtype=np.int64),
            "policy_id": [str(i) for i in policy_ids],
            "rows_used": np.full(p, int(rows_used), dtype=np.int64),
            "ess": ess_a,
            "ess_fraction": ess_a / rows_used if rows_used > 0 else np.full(p, np.nan),
            "coverage": col(coverage),
            "max_weight_share": col(max_weight_share),
            "ci_low": col(ci_low),
            "ci_high": col(ci_high),
        }
    )


def rank_order(scores) -> np.ndarray:
    """Indices that sort ``scores`` best first: higher score first, NaN last, ties by lower index.

    The one tie rule of bsel's rankings (:func:`ranks`, :func:`bsel.ope.rank_zone`, :func:`bsel.selection.rank_all`,
    the two-step selection): tied policies keep their library order, so every rank is unique.
    """
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    nan = np.isnan(s)
    key = np.where(nan, 0.0, -s)
    return np.lexsort((np.arange(s.size), key, nan))


def ranks(scores) -> np.ndarray:
    """1-based ranks (1 = best), unique, in the order of :func:`rank_order`."""
    order = rank_order(scores)
    out = np.empty(order.size, dtype=np.int64)
    out[order] = np.arange(1, order.size + 1)
    return out
