"""``bsel select`` on logs without the building's meters: the zones whose credit the logs cannot give are named
in the selection (``model_only_zones``) and in their diagnostics, picked without any OPE score (never on a
missing column read as zero), and the zones with meters are selected exactly as before."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from bsel.buildings import get_building
from bsel.cli import app
from bsel.logs import LogTable, to_arrays
from bsel.logs.credit_basis import NOT_LOGGED
from bsel.selection import Selection, SelectionConfig, select
from bsel.selection.evidence import anchor_distances
from bsel.selection.scoring import SCHEDULED_FLOOR
from bsel.validation.refine import model_floors
from bsel.workflows.select import MODEL_ONLY_CREDIT, logged_anchor, select_policies
from tests.app import TINY_LIBRARY
from tests.factories import make_library

ZONES = ["Core_mid", "Perimeter_mid_ZN_1"]
METERS = ["zone_electricity_kwh", "zone_natural_gas_kwh"]
CONFIG = SelectionConfig(n_bootstrap=0)


@pytest.fixture(scope="module")
def spec():
    return get_building("B_SF")


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    return make_library(tmp_path_factory.mktemp("lib") / "library", **TINY_LIBRARY)


@pytest.fixture(scope="module")
def frame():
    f = pd.read_csv("sample_logs/B_SF_jan.csv")
    return f[f["zone"].isin(ZONES) & (pd.to_datetime(f["timestamp"]) < "2017-01-04")].reset_index(drop=True)


def test_zones_without_meters_rest_on_the_model_alone(spec, library, frame):
    logs = LogTable.from_frame(frame.drop(columns=METERS), zones=spec.load().zone_names)
    sel = select_policies(spec, library, logs, CONFIG, zones=ZONES)
    assert sorted(sel.model_only_zones) == ZONES
    assert "no zone_electricity_kwh" in sel.model_only_zones["Core_mid"]
    for zone in ZONES:
        entry = sel.zones[zone]
        d = entry.diagnostics
        assert d["credit"] == MODEL_ONLY_CREDIT and d["credit_reason"] == sel.model_only_zones[zone]
        assert d["evidence"] == "weak" and "rests on the model alone" in d["evidence_reasons"][0]
        assert np.isnan(entry.representative_scores).all()  # nothing scored: no zeros stood in for the meters
        assert np.isnan(entry.cluster_scores).all()
        # the pick acts like the zone's own logged minimum fraction (its median while the air loop runs)
        actions = to_arrays(logs, zone).actions
        assert d["anchor"] == pytest.approx(float(np.median(actions))) == logged_anchor(logs, zone)
        distance = anchor_distances(library.bank, to_arrays(logs, zone).states, d["anchor"])
        assert entry.policy_index == int(np.argmin(distance))
    again = Selection.from_json(sel.to_json())
    assert again.model_only_zones == sel.model_only_zones
    assert json.loads(sel.to_json())["model_only_zones"] == sel.model_only_zones


def test_zones_with_meters_are_selected_as_before(spec, library, frame):
    logs = LogTable.from_frame(frame, zones=spec.load().zone_names)
    sel = select_policies(spec, library, logs, CONFIG, zones=ZONES)
    plain = select(library, logs, CONFIG, zones=ZONES, building="B_SF", floors=model_floors(spec))
    assert sel.model_only_zones == {} and "model_only_zones" not in json.loads(sel.to_json())
    assert sel.assignment() == plain.assignment()
    for zone in ZONES:
        assert "credit" not in sel.zones[zone].diagnostics
        np.testing.assert_array_equal(sel.zones[zone].representative_scores, plain.zones[zone].representative_scores)


def test_the_diagnostics_carry_each_zones_floor(spec, library):
    """The OPE of a selection with the building scores the clipped policies at each zone's constant floor and
    says so per zone; a scheduled floor (Perimeter_mid_ZN_2 of B_SF) is named and not clipped."""
    zones = ["Core_mid", "Perimeter_mid_ZN_2"]
    f = pd.read_csv("sample_logs/B_SF_jan.csv")
    f = f[f["zone"].isin(zones) & (pd.to_datetime(f["timestamp"]) < "2017-01-03")].reset_index(drop=True)
    logs = LogTable.from_frame(f, zones=spec.load().zone_names)
    floors = model_floors(spec)
    assert floors["Perimeter_mid_ZN_2"] is None and floors["Core_mid"] > 0.1
    sel = select_policies(spec, library, logs, CONFIG, zones=zones)
    plain = select(library, logs, CONFIG, zones=zones, building="B_SF")
    core, sched = sel.zones["Core_mid"].diagnostics, sel.zones["Perimeter_mid_ZN_2"].diagnostics
    assert core["floor"] == floors["Core_mid"] and core["step3_info"]["action_floor"] == floors["Core_mid"]
    assert sched["floor"] == SCHEDULED_FLOOR and sched["step3_info"]["action_floor"] is None
    assert "floor" not in plain.zones["Core_mid"].diagnostics
    # clipped at Core_mid's floor the scores change; the scheduled zone is scored as without a building
    assert not np.array_equal(
        sel.zones["Core_mid"].representative_scores, plain.zones["Core_mid"].representative_scores
    )
    np.testing.assert_array_equal(
        sel.zones["Perimeter_mid_ZN_2"].representative_scores, plain.zones["Perimeter_mid_ZN_2"].representative_scores
    )
    again = Selection.from_json(sel.to_json())
    assert again.zones["Core_mid"].diagnostics["floor"] == floors["Core_mid"]
    assert again.zones["Perimeter_mid_ZN_2"].diagnostics["floor"] == SCHEDULED_FLOOR


def test_zones_of_the_building_the_logs_lack_are_named(spec, library, frame):
    logs = LogTable.from_frame(frame[frame["zone"] == "Core_mid"], zones=spec.load().zone_names)
    sel = select_policies(spec, library, logs, CONFIG)
    assert list(sel.zones) == ["Core_mid"]
    lacking = set(spec.load().zone_names) - {"Core_mid"}
    assert set(sel.model_only_zones) == lacking and {sel.model_only_zones[z] for z in lacking} == {NOT_LOGGED}
    # the refinement in the model may move them too (the model alone can choose for them)
    from bsel.validation.validate import _refined_zones

    assert _refined_zones(sel)[0] == "Core_mid" and set(_refined_zones(sel)) == set(spec.load().zone_names)


def test_bsel_select_prints_and_writes_them(spec, library, frame, tmp_path):
    path = tmp_path / "unmetered.csv"
    frame[frame["zone"] == "Core_mid"].drop(columns=METERS).to_csv(path, index=False)
    out = tmp_path / "s.json"
    args = ["select", str(path), "-b", "B_SF", "--library", str(library.directory), "--zone", "Core_mid"]
    result = CliRunner().invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "Core_mid" in result.output and "rests on the model alone" in result.output
    assert "1 zone(s) without meter-based credit under site" in result.output
    data = json.loads(out.read_text())
    assert list(data["model_only_zones"]) == ["Core_mid"]
    assert data["zones"]["Core_mid"]["diagnostics"]["credit"] == MODEL_ONLY_CREDIT
