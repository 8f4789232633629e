"""The Gymnasium environments over the runner (real EnergyPlus, 1 simulated day)."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from bsel.buildings import get_building
from bsel.sim import PatchOptions
from bsel.sim.env import MultiZoneEnv, SingleZoneEnv


@pytest.mark.slow
def test_single_zone_view_passes_gymnasium_check_env():
    env = SingleZoneEnv(get_building("A"), "Perimeter_bot_ZN_1", PatchOptions(start="01-10", days=1))
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.parametrize("zone", ["Core_bottom", "Perimeter_top_ZN_4"])
def test_single_zone_view_applies_its_action_to_its_zone_only(zone):
    """The zone gets the agent's action; every other zone keeps the building's own schedule."""
    env = SingleZoneEnv(get_building("A"), zone, PatchOptions(start="01-10", days=1))
    try:
        env.reset(seed=0)
        terminated = False
        while not terminated:
            _, _, terminated, _, _ = env.step(np.array([0.7]))
        records = env.last_result.records
        on = records[records["hvac_on"] == 1]
        assert on.loc[on["zone"] == zone, "action"].round(6).unique().tolist() == [0.7]
        assert set(on.loc[on["zone"] != zone, "action"].round(6).unique()) == {0.3}
    finally:
        env.close()


def test_multi_zone_episode_runs_to_the_end_and_rewards_are_zone_reheat():
    env = MultiZoneEnv(get_building("A"), PatchOptions(start="01-10", days=1))
    try:
        obs, _ = env.reset(seed=0)
        assert obs.shape == (15, 6)
        total, steps, terminated = np.zeros(15), 0, False
        while not terminated:
            obs, reward, terminated, truncated, info = env.step(np.full(15, 0.2))
            total += info["zone_rewards"]
            assert reward == pytest.approx(info["zone_rewards"].sum())
            steps += 1
        assert steps == 96
        zone_reheat = env.last_result.zone_kpis.set_index("zone").loc[env.zones, "reheat_kwh"].to_numpy()
        np.testing.assert_allclose(-total, zone_reheat, rtol=1e-9, atol=1e-9)
        # a reset in the middle of an episode stops the running simulation and starts a new one
        env.reset()
        env.step(np.full(15, 0.5))
        obs, _ = env.reset()
        assert obs.shape == (15, 6)
    finally:
        env.close()
