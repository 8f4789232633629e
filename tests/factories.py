"""The one factory of small policy libraries in the tests: seeded random policies saved in the real on-disk format
(:func:`bsel.policies.save_run`) and loaded back.

Every test that needs a library builds it with :func:`make_library`; a library several test modules share is a
set of keyword arguments (:data:`GROUPED` here, ``tests.app.TINY_LIBRARY`` for the app). The tests of the format
itself (``tests/policies/test_library.py``, ``test_action_map.py``) call ``save_run`` directly: its inputs are
what they test.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from bsel.policies import PolicyLibrary, ZonePolicy, save_run

__all__ = ["GROUPED", "SELECTION_ZONES", "make_library"]

#: Observation statistics (state order of :mod:`bsel.spaces`) of a plausible building state, frozen into every
#: policy, so that random policies act differently per state.
_OBS_MEAN = np.array([0.0, 200.0, 12.0, 30.0, 21.0, 0.5])
_OBS_VAR = np.array([25.0, 1e4, 48.0, 100.0, 4.0, 0.25])
#: The range of the visited states: outdoor temperature (C), solar (W/m2), hour, humidity (%), zone temperature
#: (C), occupied (0/1).
_STATE_LOW = np.array([-15.0, 0.0, 0.0, 10.0, 17.0, 0.0])
_STATE_HIGH = np.array([10.0, 800.0, 23.0, 60.0, 25.0, 1.0])

#: Two zones of B_Denver (and of its sample logs) the selection tests select for.
SELECTION_ZONES = ("Core_mid", "Perimeter_bot_ZN_1")
#: Actor output bias of each behaviour group of :data:`GROUPED`: actions near 0.21, 0.55, 0.89.
_GROUP_BIAS = (-2.0, 0.0, 2.0)
_PER_GROUP = 4
#: The selection tests' library: 12 policies in 3 well-separated behaviour groups of 4 (ids ``g0_p0`` ...
#: ``g2_p3`` in id order, diversity weight = group, seed ``10 * group + j``), trained for the two
#: :data:`SELECTION_ZONES` in turn. The known scores of ``tests/selection/test_two_step.py`` are keyed by these
#: ids; the runtime, export and command-line tests read the actions of these weights.
GROUPED = dict(
    n_policies=len(_GROUP_BIAS) * _PER_GROUP,
    zones=SELECTION_ZONES,
    seed=tuple(10 * g + j for g in range(len(_GROUP_BIAS)) for j in range(_PER_GROUP)),
    spread=5.0,
    bias=tuple(b for b in _GROUP_BIAS for _ in range(_PER_GROUP)),
    log_std=-0.5,
    ids=tuple(f"g{g}_p{j}" for g in range(len(_GROUP_BIAS)) for j in range(_PER_GROUP)),
    diversity_weight=tuple(float(g) for g in range(len(_GROUP_BIAS)) for _ in range(_PER_GROUP)),
    n_states=20,
    run="toy",
)


def _per_policy(value, n: int, name: str) -> list:
    """``value`` for each of ``n`` policies: a scalar repeated, or a sequence of length ``n``."""
    if isinstance(value, str) or not isinstance(value, Sequence | np.ndarray):
        return [value] * n
    if len(value) != n:
        raise ValueError(f"{name}: {len(value)} values for {n} policies")
    return list(value)


def make_library(
    directory: str | Path,
    *,
    n_policies: int = 4,
    zones: Sequence[str] = ("Core_mid",),
    seed: int | Sequence[int] = 0,
    spread: float = 1.0,
    bias: float | Sequence[float] | None = None,
    log_std: float | None = None,
    ids: Sequence[str] | None = None,
    variant: str | Sequence[str] = "base",
    diversity_weight: float | Sequence[float] = 0.0,
    n_states: int = 8,
    run: str = "rand",
) -> PolicyLibrary:
    """Save ``n_policies`` seeded random policies as the run ``run`` of the library in ``directory`` and load the
    library back (with any run saved there before).

    Parameters
    ----------
    directory : the library directory (created if missing; a run of the same name is replaced).
    n_policies : how many policies.
    zones : policy ``i`` is recorded as trained for ``zones[i % len(zones)]``.
    seed : policy ``i``'s seed is ``seed + i``, or ``seed[i]`` for a sequence: its weights are drawn with
        ``torch.Generator().manual_seed(...)`` of it, and it is the manifest's ``seed``; the visited states are
        drawn with ``numpy.random.default_rng(...)`` of the first policy's seed. The ids do not depend on it:
        another seed is the same library retrained (same ids, other weights, digests and states).
    spread : factor on the actor's output weights (the initial ones are near zero): how much a policy's action
        varies with the state.
    bias : the actor's output bias (pre-squash; 0 gives actions near 0.55), one for all or one per policy;
        ``None``: each network's own near-zero initial bias.
    log_std : the log standard deviation of the (pre-squash) Gaussian; ``None``: the network's initial 0.
    ids : the policy ids; ``None``: ``"<run>/<i>"``.
    variant, diversity_weight : manifest columns, one value for all or one per policy.
    n_states : visited states per policy, ``[n_policies, n_states, 6]`` drawn uniformly over a plausible range
        (whole hours, occupancy 0 or 1).
    run : the run id (the weights and states file names).

    Returns
    -------
    PolicyLibrary
        The library in ``directory`` (``.directory``), loaded from disk.
    """
    if ids is not None and len(ids) != n_policies:
        raise ValueError(f"ids: {len(ids)} ids for {n_policies} policies")
    seeds = [seed + i for i in range(n_policies)] if isinstance(seed, int) else _per_policy(seed, n_policies, "seed")
    biases = _per_policy(bias, n_policies, "bias")
    variants = _per_policy(variant, n_policies, "variant")
    weights = _per_policy(diversity_weight, n_policies, "diversity_weight")
    policies, rows = [], []
    for i in range(n_policies):
        pol = ZonePolicy(generator=torch.Generator().manual_seed(int(seeds[i])))
        with torch.no_grad():
            pol.actor[4].weight.mul_(spread)
            if biases[i] is not None:
                pol.actor[4].bias.fill_(float(biases[i]))
            if log_std is not None:
                pol.log_std.fill_(log_std)
        pol.set_obs_stats(_OBS_MEAN, _OBS_VAR)
        policies.append(pol)
        row = dict(
            zone=zones[i % len(zones)],
            variant=variants[i],
            diversity_weight=float(weights[i]),
            seed=int(seeds[i]),
            episodes=1,
            final_return=0.0,
        )
        rows.append(row if ids is None else dict(row, policy_id=ids[i]))
    states = np.random.default_rng(int(seeds[0])).uniform(_STATE_LOW, _STATE_HIGH, size=(n_policies, n_states, 6))
    states[..., 2] = np.floor(states[..., 2])
    states[..., 5] = np.round(states[..., 5])
    save_run(directory, run, policies, rows, states.astype(np.float32), command="tests", git_commit="test")
    return PolicyLibrary.load(directory)
