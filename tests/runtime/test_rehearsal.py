"""The runtime driven in lockstep by the EnergyPlus runner of B_SF (one January day) through the CSV folder.

The validated run is the selected side of ``bsel validate``: the runner of the building's patched model
(``PatchOptions(start, days)``, controllable, ventilation floor on) under
``AssignmentController(library, resolve_assignment(...), resolve_fixed(...))``. The runtime runs the exported
ONNX models (float32) where the validated run ran the library's policies in float64 NumPy: actions agree within
the export's tolerance (1e-5, checked at export).
"""

from __future__ import annotations

import datetime as dt
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from bsel.buildings import get_building
from bsel.logs import load_logs
from bsel.runtime import CsvBuilding, CsvFolderTransport, DeployConfig, DeployRuntime, load_package
from bsel.runtime.rehearsal import SimulatedBuilding
from bsel.selection.export import EXPORT_TOLERANCE
from bsel.sim import PatchOptions, build_runner
from bsel.validation.controllers import AssignmentController, resolve_assignment, resolve_fixed
from tests.runtime.conftest import BUILDING

START, DAYS = "01-03", 1  # a Tuesday in January: the air loops run from 06:00
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runner():
    return build_runner(get_building(BUILDING), PatchOptions(start=START, days=DAYS))


@pytest.fixture(scope="module")
def validated(runner, library, selection):
    zones = list(runner.zones)
    controller = AssignmentController(
        library, resolve_assignment(library, selection, zones), resolve_fixed(selection, zones)
    )
    return runner.run(controller).records


def _rehearse(runner, package_zip, tmp_path, *, shadow=False, freeze=None):
    folder = tmp_path / "points"
    building = CsvBuilding(folder)
    runtime = DeployRuntime(
        load_package(package_zip), CsvFolderTransport(folder), DeployConfig(shadow=shadow, log_dir=tmp_path / "log")
    )
    harness = SimulatedBuilding(runtime, building, runner.zones, freeze=freeze)
    result = runner.run(harness)
    end = harness.reports[-1].timestamp + dt.timedelta(minutes=15)
    runtime.close(end, reason="end of the rehearsal")
    return harness, result, building


def _by_step(records: pd.DataFrame, zone: str, column: str) -> np.ndarray:
    return records.loc[records["zone"] == zone, column].to_numpy(dtype=float)


def test_live_writes_the_validated_actions_and_logs_selection_input(
    runner, validated, selection, package_zip, tmp_path
):
    harness, result, building = _rehearse(runner, package_zip, tmp_path)
    n_steps = len(harness.reports)
    assert n_steps == 96
    for zone in selection.zones:
        written = np.array([r.zones[zone].setpoint for r in harness.reports], dtype=float)
        assert all(r.zones[zone].command == "write" for r in harness.reports)
        want = _by_step(validated, zone, "commanded_action")
        np.testing.assert_allclose(written, want, atol=EXPORT_TOLERANCE, rtol=0)
    # every zone, the package's and the others (the building's own controller), ran as in the validated run
    got = result.records.pivot(index="timestamp", columns="zone", values="commanded_action")
    want = validated.pivot(index="timestamp", columns="zone", values="commanded_action")
    np.testing.assert_allclose(got.to_numpy(), want.to_numpy(), atol=EXPORT_TOLERANCE, rtol=0)

    # the runtime's log is a bsel log of the run: the states read and the step's action and energies
    table = load_logs(tmp_path / "log" / "log.csv", zones=runner.zones)
    log = table.frame
    assert sorted(log["zone"].unique()) == sorted(selection.zones)
    assert len(log) == len(selection.zones) * (n_steps - 1)  # the last step's energies never arrive
    recs = result.records.set_index(["timestamp", "zone"])
    log = log.set_index(["timestamp", "zone"])
    recs = recs.loc[log.index]
    for column in ("outdoor_temp_c", "zone_rh_pct", "zone_temp_c", "hour", "occupied", "hvac_on", "action"):
        np.testing.assert_array_equal(log[column].to_numpy(float), recs[column].to_numpy(float), err_msg=column)
    for column in ("direct_solar_w_m2", "reheat_kwh", "cooling_kwh", "zone_natural_gas_kwh", "zone_electricity_kwh"):
        np.testing.assert_allclose(log[column].to_numpy(float), recs[column].to_numpy(float), atol=1e-9, err_msg=column)
    assert (log["x_command"] == "write").all() and (log["x_mode"] == "live").all()
    # on exit every zone is released
    assert building.commands() == dict.fromkeys(selection.zones)
    assert building.heartbeat()["stopped"] == "end of the rehearsal"


def test_shadow_writes_nothing_and_logs_the_validated_controllers_actions(
    runner, library, selection, package_zip, tmp_path
):
    harness, result, building = _rehearse(runner, package_zip, tmp_path, shadow=True)
    assert not (tmp_path / "points" / "setpoints.csv").exists()
    assert building.commands() == {}
    zones = list(runner.zones)
    for zone in selection.zones:  # the building kept its own minimum all day
        assert np.all(harness.applied[:, zones.index(zone)] == runner.patched.defaults[zone])
    controller = AssignmentController(
        library, resolve_assignment(library, selection, zones), resolve_fixed(selection, zones)
    )
    frame = result.records
    for k, report in enumerate(harness.reports):
        rows = frame[frame["timestamp"] == report.timestamp]
        states = rows[["outdoor_temp_c", "direct_solar_w_m2", "hour", "zone_rh_pct", "zone_temp_c", "occupied"]]
        info = SimpleNamespace(default_action=harness.applied[k])  # what AssignmentController reads of StepInfo
        want = controller(states.to_numpy(float), info)
        for zone in selection.zones:
            i = zones.index(zone)
            floor = harness.applied[k][i]  # the building's own minimum of the step
            assert report.zones[zone].command == "would-write"
            assert report.zones[zone].setpoint == pytest.approx(max(want[i], floor), abs=EXPORT_TOLERANCE)
    log = pd.read_csv(tmp_path / "log" / "log.csv")
    assert set(log["x_command"]) == {"would-write"} and set(log["x_mode"]) == {"shadow"}


def test_a_frozen_point_hands_its_zone_back_within_one_step(runner, selection, package_zip, tmp_path):
    frozen_from = 40  # 10:00: the point's last value is that of 09:45
    harness, result, building = _rehearse(runner, package_zip, tmp_path, freeze={"Core_mid/zone_temp_c": frozen_from})
    commands = [r.zones["Core_mid"].command for r in harness.reports]
    # at 10:00 the 09:45 value is one step old: still used; at 10:15 it is older: the zone goes back
    assert commands[: frozen_from + 1] == ["write"] * (frozen_from + 1)
    assert commands[frozen_from + 1] == "release"
    assert set(commands[frozen_from + 2 :]) == {"building"}
    assert "stale" in harness.reports[frozen_from + 1].zones["Core_mid"].notes
    i = list(runner.zones).index("Core_mid")
    default = result.records.loc[result.records["zone"] == "Core_mid", "commanded_action"].to_numpy()
    own = harness.applied[frozen_from + 1 :, i]
    assert np.all(own == runner.patched.defaults["Core_mid"])  # the building's own minimum from 10:15 on
    np.testing.assert_array_equal(default[frozen_from + 1 :], own)
    other = [r.zones["Perimeter_bot_ZN_1"].command for r in harness.reports]
    assert set(other) == {"write"}  # the other zone keeps its policy
    events = pd.read_csv(tmp_path / "log" / "events.csv", keep_default_na=False)
    released = events[(events["zone"] == "Core_mid") & (events["event"] == "release")]
    assert "2017-01-03 10:15:00" in set(released["timestamp"])
