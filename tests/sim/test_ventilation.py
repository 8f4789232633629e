"""Each zone's outdoor-air requirement from the model, and the air it gets in a real run."""

from __future__ import annotations

import numpy as np
import pytest

from bsel.buildings import get_building
from bsel.sim import PatchOptions, build_runner
from bsel.sim.ventilation import OutdoorAirRequirement, shortfall, zone_requirements
from bsel.validation.verdict import verdict


def test_requirements_come_from_the_systems_own_outdoor_air_objects():
    model = get_building("B_SF").load()
    reqs = zone_requirements(model.epjson, model.zone_names)
    core = reqs["Core_mid"]
    assert core.source == "Controller:MechanicalVentilation" and core.method == "Sum"
    assert core.per_area_m3s_m2 == pytest.approx(0.000431773)
    a = get_building("A").load()
    per_person = zone_requirements(a.epjson, a.zone_names)["Core_mid"]  # the reference building: per person only
    assert per_person.source == "Sizing:Zone" and per_person.method == "Flow/Person"
    assert zone_requirements({}, ["Core_mid"]) == {"Core_mid": None}  # a model without one states none


def test_a_zones_requirement_rises_with_its_occupancy():
    req = OutdoorAirRequirement("x", "Sizing:Zone", "Sum", per_person_m3s=0.0025, per_area_m3s_m2=0.0003)
    need = req.required_m3s(np.array([0.0, 5.0, 20.0]), area_m2=100.0, volume_m3=None)
    np.testing.assert_allclose(need, [0.03, 0.03 + 0.0125, 0.03 + 0.05])
    most = OutdoorAirRequirement("y", "Sizing:Zone", "Maximum", per_person_m3s=0.0025, per_area_m3s_m2=0.0003)
    np.testing.assert_allclose(most.required_m3s(np.array([0.0, 20.0]), 100.0, None), [0.03, 0.05])
    gap = shortfall(np.array([0.03, 0.01, 0.0, 1.0]), np.array([0.03, 0.04, 0.0, 0.5]), np.array([1, 1, 1, 0]))
    np.testing.assert_allclose(gap, [0.0, 0.75, np.nan, np.nan])  # enough; short; nothing required; empty


def test_runs_measure_the_outdoor_air_each_zone_gets_and_the_verdict_refuses_less():
    """The air EnergyPlus delivers against the requirement, in every run's KPIs: 0.1 everywhere with the floor
    lowered starves zones the floor protects, and the verdict refuses it however much it saves."""
    spec = get_building("B_SF")
    default = build_runner(spec, PatchOptions(start="01-03", days=1)).run()
    free = build_runner(spec, PatchOptions(start="01-03", days=1, ventilation_floor=False)).run(
        lambda s, i: np.full(len(s), 0.1)
    )
    rec = default.records
    assert {"outdoor_air_m3s", "outdoor_air_required_m3s"} <= set(rec.columns)
    served = rec[(rec["occupied"] == 1) & (rec["hvac_on"] == 1)]
    assert (served["outdoor_air_m3s"] > 0).any() and served["outdoor_air_required_m3s"].gt(0).all()
    d, f = default.kpis, free.kpis
    assert np.isfinite(d.ventilation_short_h) and f.ventilation_short_h > d.ventilation_short_h
    assert d.ventilation_short_h == pytest.approx(default.zone_kpis["ventilation_short_h"].sum())
    cheap = {"total_kwh": 0.0, "hvac_electricity_kwh": 0.0, "gas_kwh": 0.0, "discomfort_kh": d.discomfort_kh}
    v = verdict(d.to_dict(), {**f.to_dict(), **cheap})  # energy and comfort fine: only the air is short
    assert not v["improvement"] and not v["ventilation_ok"] and "short of outdoor air" in v["reason"]
