"""Tests of the Streamlit app (AppTest) and one real-browser test (Playwright), with a tiny seeded library."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

#: Zones of the bundled B_Denver building (the zones of the sample log and of the source building's library).
ZONES = (
    "Core_bottom",
    "Core_mid",
    "Core_top",
    "Perimeter_bot_ZN_1",
    "Perimeter_bot_ZN_2",
    "Perimeter_bot_ZN_3",
    "Perimeter_bot_ZN_4",
    "Perimeter_mid_ZN_1",
    "Perimeter_mid_ZN_2",
    "Perimeter_mid_ZN_3",
    "Perimeter_mid_ZN_4",
    "Perimeter_top_ZN_1",
    "Perimeter_top_ZN_2",
    "Perimeter_top_ZN_3",
    "Perimeter_top_ZN_4",
)
_OBS_MEAN = np.array([0.0, 100.0, 11.5, 30.0, 22.0, 0.4])
_OBS_VAR = np.array([80.0, 4e4, 48.0, 150.0, 4.0, 0.24])


def make_tiny_library(directory: str | Path, n_runs: int = 2, seed: int = 0) -> Path:
    """A seeded library of ``n_runs * 15`` random policies (one per zone and run) in the real on-disk format."""
    from bsel.policies import ZonePolicy, save_run

    directory = Path(directory)
    rng = np.random.default_rng(seed)
    for run in range(n_runs):
        g = torch.Generator().manual_seed(seed * 100 + run)
        policies, rows = [], []
        for i, zone in enumerate(ZONES):
            pol = ZonePolicy(generator=g)
            with torch.no_grad():
                pol.actor[4].weight.mul_(30.0)
                pol.actor[4].bias.fill_(float(rng.normal(0.0, 1.5)))
                pol.log_std.fill_(-1.0)
            pol.set_obs_stats(_OBS_MEAN, _OBS_VAR)
            policies.append(pol)
            rows.append(
                dict(
                    zone=zone,
                    variant=("base", "blinds")[run % 2],
                    diversity_weight=float(run),
                    seed=run,
                    episodes=1,
                    final_return=-float(i),
                )
            )
        states = _OBS_MEAN + np.sqrt(_OBS_VAR) * rng.normal(size=(len(ZONES), 40, 6))
        states[..., 5] = (states[..., 5] > 0.4).astype(float)
        save_run(directory, f"tiny_r{run}", policies, rows, states.astype(np.float32), git_commit="test")
    return directory
