"""Tests of the Streamlit app (AppTest) and one real-browser test (Playwright), with a tiny seeded library."""

from __future__ import annotations

import numpy as np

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
#: The app's library: 30 seeded random policies, two per zone (variant ``base`` with diversity weight 0, then
#: ``blinds`` with 1; ids ``tiny/0`` ... ``tiny/29``), whose actions differ between policies and with the state:
#: ``make_library(directory, **TINY_LIBRARY)`` (:func:`tests.factories.make_library`).
TINY_LIBRARY = dict(
    n_policies=2 * len(ZONES),
    zones=ZONES,
    spread=30.0,
    bias=tuple(np.random.default_rng(0).normal(0.0, 1.5, 2 * len(ZONES))),
    log_std=-1.0,
    variant=("base",) * len(ZONES) + ("blinds",) * len(ZONES),
    diversity_weight=(0.0,) * len(ZONES) + (1.0,) * len(ZONES),
    n_states=40,
    run="tiny",
)
