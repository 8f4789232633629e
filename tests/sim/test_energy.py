"""HVAC energy as EnergyPlus counts it: bsel's totals against EnergyPlus's own end-use table (1-day runs)."""

from __future__ import annotations

import numpy as np
import pytest

from bsel.buildings.registry import get_building, pyenergyplus_data_dir
from bsel.energy import CARRIER_GROUPS, END_USES, GROUP_KPI, group_column
from bsel.sim import PatchOptions, build_runner
from bsel.sim.attribution import split_zone_energy
from bsel.sim.reports import read_end_use_table

LARGE_OFFICE = "ASHRAE901_OfficeLarge_STD2019_Denver.idf"
OUTPATIENT = "RefBldgOutPatientNew2004_Chicago.idf"
CHICAGO = "USA_IL_Chicago-OHare.Intl.AP.725300_TMY3.epw"
#: the end-use table prints GJ with two decimals: each entry is within 0.005 GJ (1.39 kWh) of the true value
TABLE_RESOLUTION_KWH = 0.005e9 / 3.6e6


def _spec(key):
    if key == "large office":  # an unseen model with a gas boiler and humidifiers, loaded by path
        data = pyenergyplus_data_dir()
        return get_building(str(data / "model" / LARGE_OFFICE), data / "weather" / CHICAGO)
    if key == "outpatient":  # 86 VAV reheat zones on 2 air loops, loaded by path
        data = pyenergyplus_data_dir()
        return get_building(str(data / "model" / OUTPATIENT), data / "weather" / CHICAGO)
    return get_building(key)


def test_a_large_model_loaded_by_path_has_its_zones_and_loops():
    model = _spec("outpatient").load()
    assert len(model.zone_names) == 86
    assert len(model.air_loops) == 2
    assert sorted(z for loop in model.air_loops.values() for z in loop.zones) == sorted(model.zone_names)
    assert all(z.air_loop in model.air_loops for z in model.zones)


@pytest.mark.parametrize("key", ["A", "C", "large office", pytest.param("outpatient", marks=pytest.mark.slow)])
def test_hvac_energy_matches_energyplus_end_use_table(key):
    runner = build_runner(_spec(key), PatchOptions(start="01-10", days=1, end_use_report=True))
    runner.keep_output = True
    result = runner.run()
    table = read_end_use_table(result.out_dir)
    kpis = result.kpis.to_dict()
    reference_total = sum(table.values())
    assert reference_total > 0
    assert kpis["total_kwh"] == pytest.approx(reference_total, rel=0.01)
    for group, kpi in GROUP_KPI.items():  # per carrier group
        ref = sum(v for (_e, g), v in table.items() if g == group)
        assert kpis[kpi] == pytest.approx(ref, rel=0.02, abs=TABLE_RESOLUTION_KWH), kpi
    for end_use in END_USES:  # per end use
        ref = sum(v for (e, _g), v in table.items() if e == end_use.key)
        got = sum(v for name, v in result.meters.items() if name.startswith(end_use.meter_prefix + ":"))
        assert got == pytest.approx(ref, rel=0.02, abs=TABLE_RESOLUTION_KWH), end_use.key
    # the breakdowns add up to the total
    assert sum(kpis[k] for k in GROUP_KPI.values()) == pytest.approx(kpis["total_kwh"], rel=1e-9)
    uses = ("heating_kwh", "cooling_kwh", "fan_kwh", "pumps_kwh", "heat_rejection_kwh", "humidification_kwh")
    assert sum(kpis[k] for k in (*uses, "heat_recovery_kwh")) == pytest.approx(kpis["total_kwh"], rel=1e-9)
    # the zone shares add up to the building, step by step and carrier by carrier
    rec = result.records
    for group, kpi in GROUP_KPI.items():
        assert rec[group_column(group)].sum() == pytest.approx(kpis[kpi], rel=1e-9, abs=1e-9)
    assert result.zone_kpis["hvac_kwh"].sum() == pytest.approx(kpis["total_kwh"], rel=1e-9)
    if key == "outpatient":  # 45 hot-water and 41 electric reheat coils, each zone's carrier as its coil says
        carriers = result.zone_kpis["reheat_carrier"].value_counts().to_dict()
        assert carriers["plant (hot water)"] == 45 and sum(carriers.values()) == 86 and kpis["gas_kwh"] > 0
    elif key != "A":  # hot-water reheat: boiler gas is counted, and paid for by the zones' reheat
        assert kpis["gas_kwh"] > 0
        assert (result.zone_kpis["reheat_carrier"] == "plant (hot water)").all()
    assert result.meters_present and all(name in result.meters for name in result.meters_present)


def test_missing_meters_are_absent_not_zero():
    result = build_runner(get_building("A"), PatchOptions(start="01-10", days=1)).run()
    assert "Humidifier:Electricity" not in result.meters  # A has no humidifier: no meter, no invented value
    assert "Heating:Electricity" in result.meters


def test_split_adds_up_and_follows_air_and_reheat():
    rng = np.random.default_rng(0)
    k, z, g = 20, 3, len(CARRIER_GROUPS)
    building = rng.uniform(5, 10, (k, g))
    heating = building * 0.5
    reheat = rng.uniform(0, 1, (k, z))
    air = rng.uniform(0, 1, (k, z))
    air[0] = 0.0  # no flow: split by floor area
    zone, own = split_zone_energy(
        building, heating, reheat, [0, None, None], np.zeros((k, g)), np.ones(k), air, np.array([1.0, 1.0, 2.0])
    )
    np.testing.assert_allclose(zone.sum(axis=1), building, rtol=1e-12)
    np.testing.assert_allclose(own[:, 0, 0], reheat[:, 0])  # electric reheat is the zone's own electricity
    shared0 = building[0] - own[0].sum(axis=0)
    np.testing.assert_allclose(zone[0] - own[0], np.outer([0.25, 0.25, 0.5], shared0))
    assert (own[:, 1:, 1] > 0).all()  # hot-water reheat takes a share of the plant's gas heating
