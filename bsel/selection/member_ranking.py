"""Steps 4-5 of the two-step selection (METHOD.md 5.4-5.5): the kept cluster's members scored with the step-5
method [SNIP*] and ranked best first; or, with an anchor (:attr:`SelectionConfig.anchor`), every policy of the
library ranked by the mean distance of its deterministic actions from the anchor over the zone's logged steps
(:func:`~bsel.selection.evidence.anchor_distances`), nearest first.

With ``step5_method="auto"`` the method is chosen from how varied the zone's logged actions are
(:func:`logged_action_notes`, :meth:`SelectionConfig.step5_for`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from bsel.logs.loader import ZoneArrays
from bsel.ope import rank_order
from bsel.policies.bank import PolicyBank
from bsel.selection.config import SelectionConfig
from bsel.selection.evidence import anchor_distances
from bsel.selection.records import RankedPolicy, as_float
from bsel.selection.scoring import Scored, Scorer, score_subset

__all__ = ["logged_action_notes", "rank_by_anchor", "rank_members"]

#: Logged actions with fewer distinct values than this (or a spread below ``_CONSTANT_STD``) are flagged as
#: nearly deterministic (METHOD.md 3: the default controller holds one constant per zone).
_FEW_DISTINCT = 3
_CONSTANT_STD = 1e-3


def logged_action_notes(data: ZoneArrays) -> tuple[dict[str, Any], list[str]]:
    """``(stats, warnings)`` of a zone's logged actions: ``logged_action_distinct`` (distinct values at 6
    decimals) and ``logged_action_std`` (fraction of the maximum flow), and a warning when they are nearly
    deterministic (the estimates then only see policies near those actions)."""
    a = np.asarray(data.actions, dtype=np.float64)
    distinct = int(np.unique(np.round(a, 6)).size)
    std = float(a.std()) if a.size else math.nan
    notes = []
    if a.size and (distinct < _FEW_DISTINCT or std < _CONSTANT_STD):
        notes.append(
            f"the logged actions are nearly deterministic ({distinct} distinct value(s), std {std:.3g}): the "
            "estimates only see policies near those actions; read ESS and coverage"
        )
    return {"logged_action_distinct": distinct, "logged_action_std": std}, notes


def rank_by_anchor(
    bank: PolicyBank, data: ZoneArrays, config: SelectionConfig
) -> tuple[np.ndarray, np.ndarray, list[RankedPolicy]]:
    """Steps 4-5 with an anchor: ``(order [P], distance [P], top_k)``, every policy ranked by its mean distance
    from ``config.anchor`` on the zone's logged steps, nearest first (a ranked policy's score is minus its
    distance)."""
    distance = anchor_distances(bank, data.states, float(config.anchor))
    order = np.argsort(distance, kind="stable")
    top_k = [
        RankedPolicy(
            policy_id=bank.ids[int(j)],
            policy_index=int(j),
            score=float(-distance[j]),
            rank=rank,
            rows_used=float(len(data)),
        )
        for rank, j in enumerate(order[: config.top_k], start=1)
    ]
    return order, distance, top_k


def rank_members(
    scorer: Scorer,
    step5_method: str,
    bank: PolicyBank,
    members: np.ndarray,
    data: ZoneArrays,
    config: SelectionConfig,
    action_floor: float | None = None,
) -> tuple[Scored, list[RankedPolicy]]:
    """Step 5: ``(scored, top_k)``, the top cluster's ``members [n]`` (indices into the library) scored with
    ``step5_method``, and the best ``config.top_k`` of them, best first (:func:`bsel.ope.rank_order`); with
    ``action_floor`` (the zone's ventilation floor) the clipped policies are scored."""
    s5 = score_subset(
        scorer, step5_method, bank, members, data, config, config.options_for(5, step5_method), action_floor
    )
    top_k = []
    for rank, j in enumerate(rank_order(s5.scores)[: config.top_k], start=1):
        d = s5.diagnostics.iloc[int(j)]
        top_k.append(
            RankedPolicy(
                policy_id=bank.ids[int(members[j])],
                policy_index=int(members[j]),
                score=float(s5.scores[j]),
                rank=rank,
                ess=as_float(d["ess"]),
                coverage=as_float(d["coverage"]),
                ci_low=as_float(d["ci_low"]),
                ci_high=as_float(d["ci_high"]),
                rows_used=as_float(d["rows_used"]),
            )
        )
    return s5, top_k
