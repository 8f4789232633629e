"""Fixtures of the experiment tests: a tiny random policy library (real EnergyPlus runs use it) and Ray."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bsel.policies import PolicyLibrary, ZonePolicy, save_run

#: Observation statistics of a plausible building state, so that random policies act differently per state.
OBS_MEAN = np.array([0.0, 100.0, 12.0, 30.0, 21.0, 0.5])
OBS_VAR = np.array([100.0, 1.0e4, 50.0, 200.0, 4.0, 0.25])


def make_library(path, n: int = 4, seed_offset: int = 0) -> PolicyLibrary:
    """``n`` seeded random policies (seeds ``seed_offset + 0..n-1``) saved as one run ``rand`` and loaded back.

    The ids (``rand/0``...) do not depend on ``seed_offset``: another offset is the same library retrained.
    """
    policies = []
    for i in range(n):
        pol = ZonePolicy(generator=torch.Generator().manual_seed(seed_offset + i))
        pol.set_obs_stats(OBS_MEAN, OBS_VAR)
        policies.append(pol)
    rows = [
        {"zone": "Core_mid", "variant": "base", "diversity_weight": 0.0, "seed": i, "episodes": 1, "final_return": 0.0}
        for i in range(n)
    ]
    states = np.random.default_rng(0).normal(size=(n, 8, 6)).astype(np.float32)
    save_run(path, "rand", policies, rows, states, command="tests", git_commit="test")
    return PolicyLibrary.load(path)


@pytest.fixture(scope="session")
def tiny_library(tmp_path_factory) -> PolicyLibrary:
    return make_library(tmp_path_factory.mktemp("library"), n=4)


@pytest.fixture(scope="module")
def ray_local():
    """One local Ray with two workers for the module (started once: Ray start-up costs seconds)."""
    from bsel.parallel import ray_session

    with ray_session(workers=2) as info:
        yield info
