"""Rewards of the logged steps, per 15-minute step, higher is better: the zone rewards of an objective.

The objective (:mod:`bsel.objective`) is the one definition used everywhere; this module only applies it to a
zone's logged arrays. ``"site"`` (the default) needs the zone's energy shares per carrier (``zone_<group>_kwh``)
and the setpoints; the thesis rewards ``"heating"`` (3.1) and ``"heating+cooling"`` (3.2) need only
``reheat_kwh`` / ``cooling_kwh``.
"""

from __future__ import annotations

import numpy as np

from bsel.objective import OBJECTIVES, Objective, canonical_objective_name, get_objective

__all__ = ["REWARDS", "canonical_reward", "compute_rewards"]

#: Every objective name a reward can be computed for (one home: :data:`bsel.objective.OBJECTIVES`).
REWARDS: tuple[str, ...] = OBJECTIVES


def canonical_reward(reward: str | Objective) -> str:
    """The canonical objective name of ``reward`` (``"3.1"`` -> ``"heating"``); ``ValueError`` otherwise."""
    if isinstance(reward, Objective):
        return reward.name
    return canonical_objective_name(reward)


def compute_rewards(data, reward: str | Objective = "heating", *, credit: np.ndarray | None = None) -> np.ndarray:
    """Per-step rewards ``[N]`` of a :class:`~bsel.logs.loader.ZoneArrays` under an objective (name or
    :class:`~bsel.objective.Objective`); an :class:`~bsel.objective.ObjectiveError` names a missing column.

    ``credit`` (``None``: the zone's share, today's reward) is a zone credit computed over the whole building's
    logs, ``[N]`` aligned with ``data``'s rows (:func:`bsel.ope.credit.zone_credits`); it is checked and returned
    as the rewards. Only whole-building objectives take one."""
    objective = get_objective(reward)
    if credit is not None:
        return _checked_credit(data, objective, credit)
    if hasattr(data, "reward_columns"):
        columns = data.reward_columns()
    else:
        columns = {"reheat_kwh": data.reheat_kwh, "cooling_kwh": data.cooling_kwh}
    n = len(np.asarray(data.reheat_kwh))
    for name, vals in columns.items():
        if np.asarray(vals).shape != (n,):
            raise ValueError(f"{name} has shape {np.asarray(vals).shape}, expected {(n,)}")
    return objective.zone_rewards(columns)


def _checked_credit(data, objective: Objective, credit) -> np.ndarray:
    if objective.is_thesis:
        raise ValueError(f"a zone credit needs a whole-building objective, got the thesis reward {objective.name!r}")
    out = np.asarray(credit, dtype=np.float64)
    n = len(np.asarray(data.actions))
    if out.shape != (n,):
        zone = getattr(data, "zone", "")
        raise ValueError(f"the credit of zone {zone!r} has shape {out.shape}, expected {(n,)} (one per logged row)")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"the credit of zone {getattr(data, 'zone', '')!r} has non-finite values")
    return out
