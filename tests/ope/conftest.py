"""Shared fixtures of the OPE tests: small seeded banks and the sample logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from bsel.logs import load_logs
from bsel.policies import PolicyBank, ZonePolicy

torch.set_num_threads(1)
SAMPLE_LOGS = Path(__file__).resolve().parents[2] / "sample_logs"
OBS_MEAN = np.array([0.0, 100.0, 11.5, 30.0, 21.0, 0.5])
OBS_VAR = np.array([50.0, 4e4, 48.0, 200.0, 4.0, 0.25])


def make_policy(seed: int, log_std: float = -0.5, scale: float = 30.0, bias: float | None = None) -> ZonePolicy:
    """A seeded ZonePolicy whose actions vary with the state and between seeds."""
    pol = ZonePolicy(generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        pol.log_std.fill_(log_std)
        pol.actor[4].weight.mul_(scale)
        pol.actor[4].bias.fill_(-1.5 + 0.3 * (seed % 7) if bias is None else bias)
        pol.set_obs_stats(OBS_MEAN, OBS_VAR)
    return pol


def make_bank(n: int = 6, offset: int = 0, **kw) -> PolicyBank:
    return PolicyBank.from_policies(
        [make_policy(offset + i, **kw) for i in range(n)], [f"p{offset + i}" for i in range(n)]
    )


@pytest.fixture(scope="session")
def bank() -> PolicyBank:
    return make_bank(6)


@pytest.fixture(scope="session")
def logs():
    return load_logs(SAMPLE_LOGS / "B_Denver_jan.csv")


@pytest.fixture(scope="session")
def explore_logs():
    return load_logs(SAMPLE_LOGS / "B_Denver_jan_explore.csv")
