"""Real EnergyPlus runs (1-2 simulated days) of the bundled buildings."""

from __future__ import annotations

import dataclasses
import json
import sqlite3

import numpy as np
import pytest

from bsel.buildings import get_building
from bsel.sim import PatchOptions, SimulationError, SimulationRunner, build_runner, patch_model
from bsel.sim.patch import MAX_WARMUP_DAYS


def _sql_run_period_meters(out_dir) -> dict[str, float]:
    """EnergyPlus's own run-period meter totals (kWh) from eplusout.sql."""
    con = sqlite3.connect(out_dir / "eplusout.sql")
    rows = con.execute(
        "SELECT d.Name, SUM(r.Value) FROM ReportData r JOIN ReportDataDictionary d "
        "ON r.ReportDataDictionaryIndex = d.ReportDataDictionaryIndex GROUP BY d.Name"
    ).fetchall()
    con.close()
    return {name: value / 3.6e6 for name, value in rows}


@pytest.mark.parametrize(
    ("key", "n_zones", "reheat", "n_loops"),
    [
        ("A", 15, "Coil:Heating:Electric", 3),
        ("B_Denver", 15, "Coil:Heating:Electric", 3),
        ("C", 22, "Coil:Heating:Water", 4),
    ],
)
def test_discovers_vav_zones_loops_and_area(key, n_zones, reheat, n_loops):
    model = get_building(key).load()
    assert len(model.zones) == n_zones
    assert {z.reheat_coil_type for z in model.zones} == {reheat}
    assert len(model.air_loops) == n_loops
    assert all(loop.cooling_coils and loop.fans for loop in model.air_loops.values())
    assert all(z.floor_area_m2 > 0 for z in model.zones)
    if key != "C":
        assert model.floor_area_m2 == pytest.approx(4982.2, rel=1e-3)  # medium office, 53 628 ft2


def test_warmup_is_capped_for_models_that_never_converge(tmp_path):
    """The model's own warm-up limits are replaced by the cap; a minimum above the cap is lowered to it (a model
    that asks for at least 6 and at most 50 warm-up days, as the outpatient prototype does, gets at most the cap)."""
    cached = get_building("B_Denver").load()
    model = dataclasses.replace(cached, epjson=cached.copy_epjson())  # the cached model stays as it is
    (building,) = model.epjson["Building"].values()
    building["minimum_number_of_warmup_days"], building["maximum_number_of_warmup_days"] = 6, 50
    data = json.loads(patch_model(model, PatchOptions(days=1, max_warmup_days=4), tmp_path).path.read_text())
    (patched,) = data["Building"].values()
    assert (patched["minimum_number_of_warmup_days"], patched["maximum_number_of_warmup_days"]) == (4, 4)


def test_patch_is_a_copy(tmp_path):
    spec = get_building("B_Denver")
    before = spec.model_path.read_bytes()
    patched = patch_model(spec.load(), PatchOptions(start="01-02", days=2), tmp_path)
    assert spec.model_path.read_bytes() == before
    data = json.loads(patched.path.read_text())
    (period,) = data["RunPeriod"].values()
    assert (period["begin_month"], period["begin_day_of_month"], period["end_day_of_month"]) == (1, 2, 3)
    assert data["Timestep"]["Timestep 1"]["number_of_timesteps_per_hour"] == 4
    assert data["Building"]["OfficeMedium"]["maximum_number_of_warmup_days"] == MAX_WARMUP_DAYS
    term = data["AirTerminal:SingleDuct:VAV:Reheat"]["Core_mid VAV Box Component"]
    assert term["minimum_air_flow_fraction_schedule_name"] == "Core_mid MinFlow Sched"


def test_unactuated_patch_reproduces_unpatched_totals(tmp_path):
    """The scheduled-actuator patch initialised to the model's values changes nothing when not actuated."""
    spec = get_building("B_Denver")
    opts = PatchOptions(start="01-09", days=2, controllable=False, meter_report=True)
    patched = patch_model(spec.load(), opts, tmp_path / "patched")
    reference = patch_model(spec.load(), opts, tmp_path / "reference")
    data = json.loads(reference.path.read_text())
    original = spec.load().epjson["AirTerminal:SingleDuct:VAV:Reheat"]
    data["AirTerminal:SingleDuct:VAV:Reheat"] = original  # the model's own terminals, no MinFlow schedules
    reference.path.write_text(json.dumps(data))
    totals = []
    for pm in (patched, reference):
        result = SimulationRunner(pm, spec.weather_path, keep_output=True).run()
        totals.append(_sql_run_period_meters(result.out_dir))
    assert totals[0]["Electricity:HVAC"] > 0
    for name in ("Electricity:HVAC", "NaturalGas:HVAC", "Heating:Electricity", "Fans:Electricity"):
        assert totals[0][name] == pytest.approx(totals[1][name], rel=1e-9), name


def test_energy_sums_match_energyplus_meters():
    spec = get_building("B_Denver")
    runner = build_runner(spec, PatchOptions(start="01-09", days=2, meter_report=True))
    runner.keep_output = True
    result = runner.run()
    meters = _sql_run_period_meters(result.out_dir)
    rec = result.records
    # per-zone reheat accumulated per system step == EnergyPlus's electric heating meter (reheat coils only here)
    assert rec["reheat_kwh"].sum() == pytest.approx(meters["Heating:Electricity"], rel=1e-6)
    assert result.meters["Heating:Electricity"] == pytest.approx(meters["Heating:Electricity"], rel=1e-6)
    assert result.kpis.fan_kwh == pytest.approx(meters["Fans:Electricity"], rel=1e-6)
    assert result.kpis.gas_kwh == pytest.approx(result.meters["Heating:NaturalGas"], rel=1e-12)  # AHU furnace


def test_records_follow_the_log_format_and_actions_take_effect():
    spec = get_building("A")
    runner = build_runner(spec, PatchOptions(start="01-10", days=1, ventilation_floor=False))  # A's own is 0.3
    calls = []

    def low(states, info):
        calls.append(info.step)
        assert states.shape == (15, 6)
        return np.full(len(states), 0.1)

    low_run = runner.run(low)
    high_run = runner.run(lambda s, i: np.full(len(s), 1.0))
    assert calls == list(range(96))  # one call per step, none during warm-up or sizing
    rec = low_run.records
    assert len(rec) == 96 * 15
    assert rec["timestamp"].iloc[0].strftime("%Y-%m-%d %H:%M") == "2017-01-10 00:00"
    on = rec["hvac_on"] == 1
    assert on.any() and (~on).any()
    np.testing.assert_allclose(rec.loc[on, "action"], 0.1)  # the fraction in effect is the commanded one
    assert (rec.loc[~on, "action"] == 0).all()
    assert high_run.kpis.reheat_kwh > 2 * low_run.kpis.reheat_kwh
    assert set(low_run.zone_kpis["zone"]) == set(runner.zones)
    assert low_run.hvac_timesteps >= 96 and high_run.hvac_timesteps >= 96  # at least one per 15-minute step


def test_default_controller_of_controllable_patch_follows_model_values():
    spec = get_building("B_Denver")
    result = build_runner(spec, PatchOptions(start="01-10", days=1)).run()
    rec = result.records[result.records["hvac_on"] == 1]
    core_mid = rec[rec["zone"] == "Core_mid"]["action"]
    np.testing.assert_allclose(core_mid, 0.256)  # the model's constant minimum for Core_mid


def test_every_action_keeps_the_zones_ventilation_floor():
    """A controller asking for 0.1 everywhere gets at least each zone's own minimum of the step (constant or
    scheduled); with the floor lowered knowingly it gets 0.1."""
    spec = get_building("B_Denver")
    model = spec.load()
    floored = build_runner(spec, PatchOptions(start="01-10", days=1)).run(lambda s, i: np.full(len(s), 0.1))
    free = build_runner(spec, PatchOptions(start="01-10", days=1, ventilation_floor=False)).run(
        lambda s, i: np.full(len(s), 0.1)
    )
    default = build_runner(spec, PatchOptions(start="01-10", days=1)).run()
    on = floored.records["hvac_on"] == 1
    rec, ref = floored.records[on], default.records[on]
    for z in model.zones:
        got = rec.loc[rec["zone"] == z.name, "commanded_action"].to_numpy()
        own = ref.loc[ref["zone"] == z.name, "action"].to_numpy()  # the default controller's value per step
        np.testing.assert_allclose(got, np.maximum(own, 0.1), atol=1e-9, err_msg=z.name)
        if z.min_flow_fraction is not None and z.min_flow_fraction > 0.1:
            assert (got >= z.min_flow_fraction - 1e-9).all()
    scheduled = [z.name for z in model.zones if z.min_flow_fraction is None]
    assert scheduled, "B_Denver has a zone whose minimum is scheduled"
    np.testing.assert_allclose(free.records.loc[free.records["hvac_on"] == 1, "commanded_action"], 0.1)
    assert floored.kpis.total_kwh != free.kpis.total_kwh


def test_exception_inside_controller_is_reraised():
    runner = build_runner(get_building("B_Denver"), PatchOptions(start="01-10", days=1))

    def broken(states, info):
        if info.step == 5:
            raise ZeroDivisionError("controller bug at step 5")
        return None

    with pytest.raises(ZeroDivisionError, match="step 5"):
        runner.run(broken)


def test_energyplus_failure_carries_severe_lines(tmp_path):
    spec = get_building("B_Denver")
    patched = patch_model(spec.load(), PatchOptions(start="01-10", days=1), tmp_path)
    data = json.loads(patched.path.read_text())
    data["AirTerminal:SingleDuct:VAV:Reheat"]["Core_mid VAV Box Component"][
        "minimum_air_flow_fraction_schedule_name"
    ] = "No Such Schedule"
    patched.path.write_text(json.dumps(data))
    with pytest.raises(SimulationError, match="(?is)Severe.*no such schedule") as info:
        SimulationRunner(patched, spec.weather_path).run()
    assert any("Fatal" in line for line in info.value.severe_lines)


def test_school_with_hot_water_reheat_and_gas_boiler():
    result = build_runner(get_building("C"), PatchOptions(start="01-10", days=1)).run()
    rec = result.records
    assert rec["zone"].nunique() == 22
    assert rec["reheat_kwh"].sum() > 0
    assert result.kpis.gas_kwh > 0
    assert np.isfinite(rec.select_dtypes("number").to_numpy()).all()


def test_bad_start_date():
    with pytest.raises(ValueError, match="MM-DD"):
        PatchOptions(start="January").period()
    with pytest.raises(ValueError, match="31 December"):
        PatchOptions(start="12-20", days=30).period()


def test_runs_release_their_energyplus_callbacks():
    """pyenergyplus keeps callbacks in a global list; the runner removes its own so nothing leaks per run."""
    import gc
    import weakref

    from pyenergyplus import runtime

    runner = build_runner(get_building("B_Denver"), PatchOptions(start="01-10", days=1))
    runner.run()
    n_after_first = len(runtime.all_callbacks)

    class Probe:
        def __call__(self, states, info):
            return None

    probe = Probe()
    ref = weakref.ref(probe)
    runner.run(probe)
    del probe
    gc.collect()
    assert len(runtime.all_callbacks) == n_after_first
    assert ref() is None  # the controller (and what it holds) is freed after the run


def test_an_autosized_minimum_fraction_is_refused_with_what_to_do():
    """A terminal whose constant minimum fraction is ``Autosize`` (RefBldgPrimarySchoolNew2004 has them) is refused
    with the terminal, the field and where EnergyPlus reports the sized value, never a bare conversion error."""
    from bsel.sim.model import ModelError, discover

    cached = get_building("B_SF").load()
    epjson = cached.copy_epjson()
    term = epjson["AirTerminal:SingleDuct:VAV:Reheat"]["Core_mid VAV Box Component"]
    term["zone_minimum_air_flow_input_method"] = "Constant"
    term["constant_minimum_air_flow_fraction"] = "Autosize"
    with pytest.raises(ModelError, match=r"Core_mid VAV Box Component.*Constant Minimum Air Flow Fraction.*Autosize"):
        discover(cached.source, epjson)
