"""The objective: one price for a run's energy and discomfort, and no silent zero for what a run lacks."""

from __future__ import annotations

import pytest

from bsel.objective import ObjectiveError, get_objective

KPIS = {
    "total_kwh": 100.0,
    "hvac_electricity_kwh": 60.0,
    "gas_kwh": 40.0,
    "district_heating_kwh": 0.0,
    "district_cooling_kwh": 0.0,
    "other_fuels_kwh": 0.0,
    "reheat_kwh": 30.0,
    "cooling_kwh": 10.0,
    "discomfort_total_kh": 2.0,
}


def test_site_value_prices_energy_and_discomfort():
    site = get_objective("site")
    assert site.energy(KPIS) == pytest.approx(100.0)
    assert site.value(KPIS) == pytest.approx(-(100.0 + site.comfort_weight * 2.0))


def test_a_run_without_discomfort_is_an_error_not_a_zero():
    kpis = {k: v for k, v in KPIS.items() if k != "discomfort_total_kh"}
    with pytest.raises(ObjectiveError, match="discomfort_total_kh"):
        get_objective("site").value(kpis)
    assert get_objective("heating").value(kpis) == pytest.approx(-30.0)  # the thesis reward prices no comfort


def test_a_missing_carrier_is_an_error():
    kpis = {k: v for k, v in KPIS.items() if k != "gas_kwh"}
    with pytest.raises(ObjectiveError, match="gas_kwh"):
        get_objective("site").energy(kpis)
