"""Rewards of the logged steps (method.md 1), per 15-minute step, in minus kWh: higher is better.

``"heating"`` (thesis reward 3.1, also ``"3.1"``): ``-reheat_kwh``, the zone's VAV reheat energy.
``"heating+cooling"`` (reward 3.2, also ``"3.2"``): ``-(reheat_kwh + cooling_kwh)``, adding the cooling energy of the
zone's air loop (shared by the zones on that loop, so it shifts all of a loop's zones alike).
"""

from __future__ import annotations

import numpy as np

__all__ = ["REWARDS", "canonical_reward", "compute_rewards"]

#: Reward names and what they sum (each term enters with a minus sign).
REWARDS: dict[str, tuple[str, ...]] = {
    "heating": ("reheat_kwh",),
    "heating+cooling": ("reheat_kwh", "cooling_kwh"),
}
_ALIASES = {"3.1": "heating", "3.2": "heating+cooling", "heating_cooling": "heating+cooling"}


def canonical_reward(reward: str) -> str:
    """The canonical name of ``reward`` (``"heating"`` or ``"heating+cooling"``); ``ValueError`` otherwise."""
    key = str(reward).strip().lower()
    key = _ALIASES.get(key, key)
    if key not in REWARDS:
        raise ValueError(f"unknown reward {reward!r}; choose one of {sorted(REWARDS) + sorted(_ALIASES)}")
    return key


def compute_rewards(data, reward: str = "heating") -> np.ndarray:
    """Per-step rewards ``[N]`` (minus kWh) of a :class:`~bsel.logs.loader.ZoneArrays` (or anything with
    ``reheat_kwh`` / ``cooling_kwh`` arrays)."""
    terms = REWARDS[canonical_reward(reward)]
    out = np.zeros(len(np.asarray(data.reheat_kwh)), dtype=np.float64)
    for name in terms:
        vals = np.asarray(getattr(data, name), dtype=np.float64)
        if vals.shape != out.shape:
            raise ValueError(f"{name} has shape {vals.shape}, expected {out.shape}")
        out -= vals
    if not np.all(np.isfinite(out)):
        raise ValueError("rewards contain non-finite values (check reheat_kwh / cooling_kwh in the logs)")
    return out
