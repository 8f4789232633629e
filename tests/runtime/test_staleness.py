"""The staleness limits of ``bsel deploy`` as stated options: a point not updated for longer than
``--stale-after`` steps, or a sensor whose value has not changed for longer than ``--frozen-after`` steps (a
BACnet reading is stamped when read, so this is its only staleness sign), hands its zone back at the first step
past the limit; the other zones keep their policies."""

from __future__ import annotations

import datetime as dt
import time

import pandas as pd
import pytest
from typer.testing import CliRunner

from bsel.cli import app
from bsel.errors import InputError
from bsel.runtime import CsvBuilding, CsvFolderTransport, DeployConfig, DeployRuntime, SafetyConfig, load_package
from bsel.runtime.bacnet import BacnetTransport
from bsel.runtime.safety import FROZEN_CHECKED
from tests.runtime.test_bacnet import VirtualDevice, _free_udp_port, _map

T0 = dt.datetime(2017, 1, 3, 9, 0)
STEP = dt.timedelta(minutes=15)
ZONES = ("Core_mid", "Perimeter_bot_ZN_1")


def _points(k: int) -> dict[str, float]:
    """Every needed point, each sensor's value changing from step to step as a live one does."""
    values = {"site/outdoor_temp_c": 8.0 + 0.1 * k, "site/direct_solar_w_m2": 150.0}
    for zone in ZONES:
        values |= {
            f"{zone}/zone_rh_pct": 35.0 + 0.1 * k,
            f"{zone}/zone_temp_c": 21.0 + 0.05 * k,
            f"{zone}/occupied": 1.0,
            f"{zone}/building_min_fraction": 0.25,
        }
    return values


def _csv_runtime(package_zip, tmp_path, safety: SafetyConfig):
    building = CsvBuilding(tmp_path / "points")
    config = DeployConfig(log_dir=tmp_path / "log", safety=safety)
    return DeployRuntime(load_package(package_zip), CsvFolderTransport(tmp_path / "points"), config), building


def test_the_limits_are_stated_options_with_defaults():
    config = SafetyConfig()
    assert config.stale_after_steps == 1.0 and config.frozen_after_steps == 16.0
    assert FROZEN_CHECKED == {"outdoor_temp_c", "zone_temp_c", "zone_rh_pct"}
    assert SafetyConfig(frozen_after_steps=None).frozen_after_steps is None
    with pytest.raises(InputError, match="frozen_after_steps must be > 0"):
        SafetyConfig(frozen_after_steps=0)
    with pytest.raises(InputError, match="stale_after_steps must be > 0"):
        SafetyConfig(stale_after_steps=-1)


def test_a_value_that_stops_changing_hands_its_zone_back_at_the_first_step_past_the_limit(package_zip, tmp_path):
    runtime, building = _csv_runtime(package_zip, tmp_path, SafetyConfig(frozen_after_steps=3, resume_after_steps=1))
    commands, notes = [], []
    for k in range(7):
        values = _points(k)
        if k < 5:
            values["Core_mid/zone_temp_c"] = 21.0  # measured 21.0 from 09:00 to 10:00, fresh timestamps each step
        building.publish(values, T0 + k * STEP)
        step = runtime.step(T0 + k * STEP)
        commands.append(step.zones["Core_mid"].command)
        notes.append(step.zones["Core_mid"].notes)
        assert step.zones["Perimeter_bot_ZN_1"].command == "write"  # its sensors change: it keeps its policy
    # unchanged for 0, 1, 2, 3 steps: used; at 10:00 for 4 > 3 steps: frozen, handed back; 10:15: it changed
    # again (good inputs for one step: taken again, resume_after_steps=1)
    assert commands == ["write"] * 4 + ["release", "write", "write"]
    assert notes[4] == ("Core_mid/zone_temp_c: frozen (the value 21 unchanged since 2017-01-03 09:00:00, 3600 s)")
    runtime.close(T0 + 7 * STEP)


def test_stale_after_a_stated_number_of_steps(package_zip, tmp_path):
    runtime, building = _csv_runtime(package_zip, tmp_path, SafetyConfig(stale_after_steps=2))
    commands = []
    for k in range(5):
        values = _points(k)
        building.publish(values, T0 + k * STEP)
        if k >= 1:  # the building side stops updating Core_mid's humidity after 09:15
            building.publish({"Core_mid/zone_rh_pct": _points(1)["Core_mid/zone_rh_pct"]}, T0 + STEP)
        commands.append(runtime.step(T0 + k * STEP).zones["Core_mid"].command)
    # 09:30: one step old, 09:45: two steps (the limit), 10:00: three steps: stale, handed back
    assert commands == ["write", "write", "write", "write", "release"]
    runtime.close(T0 + 5 * STEP)


def test_a_frozen_bacnet_sensor_is_handed_back(package_zip, tmp_path):
    values = {n: v for n, v in _points(0).items()}
    device = VirtualDevice(_free_udp_port(), values, ZONES)
    try:
        safety = SafetyConfig(frozen_after_steps=2)
        runtime = DeployRuntime(
            load_package(package_zip), BacnetTransport(_map(device)), DeployConfig(log_dir=tmp_path, safety=safety)
        )
        commands = []
        with runtime:
            for k in range(4):
                for name, value in _points(k).items():
                    if name != "Perimeter_bot_ZN_1/zone_rh_pct":  # this sensor's value stays 35.0
                        device.set(name, presentValue=value)
                step = runtime.step(T0 + k * STEP)
                commands.append(step.zones["Perimeter_bot_ZN_1"].command)
                assert step.zones["Core_mid"].command == "write"
        assert commands == ["write", "write", "write", "release"]
        assert "Perimeter_bot_ZN_1/zone_rh_pct: frozen" in step.zones["Perimeter_bot_ZN_1"].notes
        assert device.slot("Perimeter_bot_ZN_1") is None
    finally:
        device.close()


def test_bsel_deploy_takes_the_limits(package_zip, tmp_path):
    folder = tmp_path / "io"
    building = CsvBuilding(folder)
    now = dt.datetime.now(dt.UTC).replace(tzinfo=None) - dt.timedelta(seconds=time.timezone)
    building.publish(_points(0), now)
    runner = CliRunner()
    args = ["deploy", str(package_zip), "--folder", str(folder), "--shadow", "--interval", "1", "--steps", "1"]
    result = runner.invoke(app, [*args, "--stale-after", "600", "--frozen-after", "3"])
    assert result.exit_code == 0, result.output
    events = pd.read_csv(folder / "log" / "events.csv", keep_default_na=False)
    start = events.loc[events["event"] == "start", "detail"].iloc[0]
    assert "stale_after_steps=600.0" in start and "frozen_after_steps=3.0" in start
    off = runner.invoke(app, [*args, "--stale-after", "600", "--frozen-after", "0"])
    assert off.exit_code == 0, off.output
    events = pd.read_csv(folder / "log" / "events.csv", keep_default_na=False)
    assert "frozen_after_steps=None" in events.loc[events["event"] == "start", "detail"].iloc[-1]
    bad = runner.invoke(app, [*args, "--stale-after", "0"])
    assert bad.exit_code == 2 and "stale_after_steps must be > 0" in bad.output
