"""The clipped policy ``a = max(policy action, floor)`` that the building actually runs (METHOD.md 4).

Every controller's minimum air-flow fraction is raised to the zone's ventilation floor before EnergyPlus sees it,
and exported models apply ``max(action, floor)``; the OPE scores that clipped policy when it is given the floor
(``action_floor`` of :func:`bsel.ope.score_policies`). This module holds the floor's checks and its images in the
two spaces the estimators work in: the pre-action space of each action map (GK, GN*, SNIP*) and the behaviour
model's action bins (IPW, SNIPW).
"""

from __future__ import annotations

import numpy as np

from bsel.errors import InputError
from bsel.ope.behaviour import pre_squash_edges
from bsel.spaces import ACTION_HIGH

__all__ = ["check_action_floor", "floor_bins", "pre_action_floor"]


def check_action_floor(floor, n_rows: int, zone: str = "") -> np.ndarray | None:
    """The floor of ``n_rows`` logged rows as ``[n_rows]`` float64 (``None`` stays ``None``: no clipping).

    Parameters
    ----------
    floor : ``None``, a number, or ``[n_rows]`` per-row floors; fractions of the maximum air flow in ``[0, 1]``.
    n_rows : rows of the zone's data (before any row filter).
    zone : named in the error.

    Raises
    ------
    InputError
        If the floor is not finite, outside ``[0, ACTION_HIGH]`` or of another length than the rows.
    """
    if floor is None:
        return None
    where = f" of zone {zone!r}" if zone else ""
    try:
        f = np.asarray(floor, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"action_floor{where} must be a number or a per-row array, got {floor!r}") from exc
    if f.ndim == 0:
        f = np.full(n_rows, float(f))
    if f.ndim != 1 or len(f) != n_rows:
        raise InputError(f"action_floor{where} must be a number or [{n_rows}] per-row floors, got shape {f.shape}")
    bad = np.flatnonzero(~(np.isfinite(f) & (f >= 0.0) & (f <= ACTION_HIGH)))
    if bad.size:
        raise InputError(
            f"action_floor{where}: row {int(bad[0])} is {float(f[bad[0]])!r}, expected a fraction of the maximum "
            f"air flow in [0, {ACTION_HIGH:g}]"
        )
    return f


def pre_action_floor(floor: np.ndarray, clipped: bool) -> np.ndarray:
    """The floor ``[N]`` in the pre-action space of one action map: a pre-action ``x`` has ``to_action(x) <= f``
    exactly when ``x <= pre_action_floor(f)``. A floor at or below the action range maps to ``-inf`` (no policy
    is ever raised by it), one at its top to ``+inf`` (every policy is)."""
    return pre_squash_edges(np.asarray(floor, dtype=np.float64), open_ends=False, clipped=bool(clipped))


def floor_bins(floor: np.ndarray, edges: np.ndarray, open_ends: bool) -> np.ndarray:
    """The action bin ``[N]`` int64 that holds each row's floor (numpy's histogram convention, as
    :func:`~bsel.ope.behaviour.bin_index`). With ``open_ends`` a floor outside the edges lies in the outer bin;
    without, one below the first edge gets ``-1`` (in no bin: every bin lies above it) and one above the last
    edge ``K`` (every bin lies below it)."""
    f = np.asarray(floor, dtype=np.float64)
    k = len(edges) - 1
    idx = np.clip(np.searchsorted(edges, f, side="right") - 1, 0, k - 1)
    if not open_ends:
        idx = np.where(f < edges[0], -1, np.where(f > edges[-1], k, idx))
    return idx.astype(np.int64)
