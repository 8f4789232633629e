"""Fixtures of the experiment tests: a tiny random policy library (real EnergyPlus runs use it) and Ray."""

from __future__ import annotations

import pytest

from bsel.policies import PolicyLibrary
from tests.factories import make_library


@pytest.fixture(scope="session")
def tiny_library(tmp_path_factory) -> PolicyLibrary:
    """Four seeded random policies for Core_mid (ids ``rand/0`` ... ``rand/3``)."""
    return make_library(tmp_path_factory.mktemp("library"), n_policies=4)


@pytest.fixture(scope="module")
def ray_local():
    """One local Ray with two workers for the module (started once: Ray start-up costs seconds)."""
    from bsel.parallel import ray_session

    with ray_session(workers=2) as info:
        yield info
