"""Behaviour features of the library's policies for one target zone (METHOD.md 5.1, thesis 4.3.1).

A policy's feature vector is its deterministic action (VAV minimum air-flow fraction, in [0.1, 1]) at m states:
m-1 states sampled once, with the selection seed, from the visited states pooled over the whole library, and
the target zone's initial logged state as the last element. The m-1 pooled states are the same for every
target zone; only the last state (and so the last column of the features) changes from zone to zone.
"""

from __future__ import annotations

import numpy as np
import torch

from bsel.logs.loader import LogTable
from bsel.policies.bank import PolicyBank
from bsel.policies.library import PolicyLibrary
from bsel.spaces import STATE_DIM, STATE_NAMES

__all__ = ["feature_states", "initial_state", "policy_features", "pooled_feature_states"]


def pooled_feature_states(library: PolicyLibrary, n_states: int, seed: int) -> np.ndarray:
    """The m-1 library states of the features: one seeded sample of the pooled visited states.

    Parameters
    ----------
    library : the policy library.
    n_states : m, the feature length (>= 1); ``m - 1`` states are drawn.
    seed : the selection seed (:meth:`PolicyLibrary.pooled_states` draws without replacement with it).

    Returns
    -------
    float32 array ``[m - 1, 6]``, state order of :data:`bsel.spaces.STATE_NAMES`.
    """
    if n_states < 1:
        raise ValueError(f"n_states must be >= 1; got {n_states}")
    if n_states == 1:
        return np.zeros((0, STATE_DIM), dtype=np.float32)
    return np.asarray(library.pooled_states(n_states - 1, seed), dtype=np.float32).reshape(n_states - 1, STATE_DIM)


def initial_state(logs: LogTable, zone: str) -> np.ndarray:
    """The zone's first logged state, float32 ``[6]``.

    It is the state at the start of the logs whether or not the air loop ran in that step (the features
    describe how a policy would act there, not an OPE sample, so the HVAC-off filter does not apply).

    Raises
    ------
    UnknownZoneError
        (a ``KeyError``) if the logs have no rows of ``zone``.
    """
    zf = logs.zone_frame(zone)  # sorted by timestamp
    return zf.loc[0, list(STATE_NAMES)].to_numpy(dtype=np.float32)


def feature_states(pooled: np.ndarray, init_state: np.ndarray) -> np.ndarray:
    """Stack the pooled states ``[m-1, 6]`` and the zone's initial state ``[6]`` into ``[m, 6]`` (float32)."""
    pooled = np.asarray(pooled, dtype=np.float32).reshape(-1, STATE_DIM)
    init = np.asarray(init_state, dtype=np.float32).reshape(1, STATE_DIM)
    return np.concatenate([pooled, init], axis=0)


def policy_features(bank: PolicyBank, states: np.ndarray) -> np.ndarray:
    """Deterministic actions of every policy at ``states``: the feature matrix.

    Parameters
    ----------
    bank : P policies.
    states : ``[m, 6]`` raw state units (:func:`feature_states`).

    Returns
    -------
    float64 array ``[P, m]`` of actions in [0.1, 1]; row ``p`` is policy ``p``'s feature vector.
    """
    states = np.asarray(states, dtype=np.float32)
    if states.ndim != 2 or states.shape[1] != STATE_DIM:
        raise ValueError(f"states must be [m, {STATE_DIM}], got {states.shape}")
    with torch.no_grad():
        actions = bank.deterministic_action(states)
    return actions.numpy().astype(np.float64)
