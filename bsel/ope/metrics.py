"""How well a selection method ranks policies against the ground truth (docs/METHOD.md section 6).

Scores and true values follow the same convention: higher is better (a true value is minus the zone's energy
over the evaluation period). Both metrics are per zone:

- :func:`spearman`: the *signed* Spearman rank correlation between scores and true values. The published code
  took its absolute value, which made a method that ranks the policies exactly backwards look perfect; here a
  reversed ranking scores -1.
- :func:`regret_at_k`: normalised Regret@k as in DOPE (Fu et al., 2021),
  ``(V* - max over the estimated top-k of V) / (V_max - V_min)``, with ``V* = V_max``: 0 when the truly best
  policy is among the k best-scored ones, 1 when the best of them is the worst policy.

:func:`ranking_metrics` computes both for every (zone, method) of a table of scores.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats

__all__ = ["ranking_metrics", "regret_at_k", "spearman"]


def _pair(scores: Sequence[float] | np.ndarray, true_values: Sequence[float] | np.ndarray) -> tuple[np.ndarray, ...]:
    s = np.asarray(scores, dtype=float)
    v = np.asarray(true_values, dtype=float)
    if s.ndim != 1 or v.ndim != 1:
        raise ValueError(f"scores and true_values must be 1-D, got shapes {s.shape} and {v.shape}")
    if s.shape != v.shape:
        raise ValueError(f"scores and true_values must have the same length, got {len(s)} and {len(v)}")
    return s, v


def spearman(scores: Sequence[float] | np.ndarray, true_values: Sequence[float] | np.ndarray) -> float:
    """Signed Spearman rank correlation between estimated scores and true values.

    Parameters
    ----------
    scores : shape (n_policies,), the method's scores (higher = estimated better).
    true_values : shape (n_policies,), the policies' true values (higher = better), same order.

    Returns
    -------
    float
        In [-1, 1]: 1 for the same ranking, -1 for the reversed one. Ties get average ranks
        (:func:`scipy.stats.spearmanr`). NaN when the correlation is undefined: fewer than two distinct values
        in ``scores`` or in ``true_values`` (fewer than two policies, or a method that scores every policy the
        same), or any NaN in either input (a failed estimate is not silently dropped).
    """
    s, v = _pair(scores, true_values)
    if np.isnan(s).any() or np.isnan(v).any() or len(np.unique(s)) < 2 or len(np.unique(v)) < 2:
        return float("nan")
    return float(stats.spearmanr(s, v).statistic)


def regret_at_k(scores: Sequence[float] | np.ndarray, true_values: Sequence[float] | np.ndarray, k: int) -> float:
    """Normalised Regret@k: how much worse the best of the k top-scored policies is than the best policy.

    Parameters
    ----------
    scores : shape (n_policies,), the method's scores (higher = estimated better).
    true_values : shape (n_policies,), the true values (higher = better), same order.
    k : how many top-scored policies are kept (``k >= 1``; more than ``n_policies`` keeps them all).

    Returns
    -------
    float
        ``(V_max - max of V over the top-k by score) / (V_max - V_min)`` in [0, 1]; 0 when all true values are
        equal. Scores tied at the k-th place are broken pessimistically (the tied policy with the lower true
        value counts as ranked higher), so the result does not depend on the input order and a method gains
        nothing from ties: one that scores every policy the same gets the regret of the worst policy. NaN for
        no policies or any NaN in either input.
    """
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
        raise ValueError(f"k must be a positive integer, got {k!r}")
    s, v = _pair(scores, true_values)
    if len(s) == 0 or np.isnan(s).any() or np.isnan(v).any():
        return float("nan")
    v_max, v_min = v.max(), v.min()
    if v_max == v_min:
        return 0.0
    order = np.lexsort((v, -s))  # by score descending, then true value ascending
    best_kept = v[order[: int(k)]].max()
    return float((v_max - best_kept) / (v_max - v_min))


def ranking_metrics(scores: pd.DataFrame, truth: pd.DataFrame, ks: Sequence[int] = (1, 5)) -> pd.DataFrame:
    """Spearman correlation and normalised Regret@k per (zone, method).

    Parameters
    ----------
    scores : columns ``policy_id, zone, method, score``, one row per (policy, zone, method).
    truth : columns ``policy_id, zone, value``, one row per (policy, zone); other columns are ignored (a frame
        from :meth:`bsel.store.ResultsStore.ground_truth` fits as is).
    ks : the k of the Regret@k columns.

    Returns
    -------
    pandas.DataFrame
        Columns ``zone, method, spearman, regret@<k>`` for each k, ``n_policies``; one row per (zone, method)
        with at least one scored policy that has a true value, sorted by zone then method. Policies without a
        true value are left out (``n_policies`` counts those used).

    Raises
    ------
    ValueError
        On missing columns, repeated (policy_id, zone, method) scores or repeated (policy_id, zone) true
        values, or a k that is not a positive integer.
    """
    for frame, name, cols in (
        (scores, "scores", ["policy_id", "zone", "method", "score"]),
        (truth, "truth", ["policy_id", "zone", "value"]),
    ):
        missing = [c for c in cols if c not in frame.columns]
        if missing:
            raise ValueError(f"{name} lacks columns {missing}")
    if scores.duplicated(["policy_id", "zone", "method"]).any():
        raise ValueError("scores has more than one row for some (policy_id, zone, method)")
    if truth.duplicated(["policy_id", "zone"]).any():
        raise ValueError("truth has more than one row for some (policy_id, zone)")
    ks = tuple(ks)
    for k in ks:
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise ValueError(f"ks must be positive integers, got {ks!r}")

    joined = scores[["policy_id", "zone", "method", "score"]].merge(
        truth[["policy_id", "zone", "value"]], on=["policy_id", "zone"], how="inner", validate="many_to_one"
    )
    columns = ["zone", "method", "spearman", *(f"regret@{k}" for k in ks), "n_policies"]
    rows = []
    for (zone, method), group in joined.groupby(["zone", "method"], sort=True):
        s, v = group["score"].to_numpy(float), group["value"].to_numpy(float)
        rows.append([zone, method, spearman(s, v), *(regret_at_k(s, v, k) for k in ks), len(group)])
    out = pd.DataFrame(rows, columns=columns)
    return out.astype({"n_policies": "int64"})
