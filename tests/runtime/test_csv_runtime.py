"""The runtime on a CSV folder, step by step: the package checks, the safety rules, hand-backs, the log, exit."""

from __future__ import annotations

import datetime as dt
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
import zipfile

import numpy as np
import onnxruntime as ort
import pandas as pd
import pytest

from bsel.errors import InputError
from bsel.logs.schema import COLUMN_BY_NAME, OPTIONAL_COLUMNS, REQUIRED_COLUMNS
from bsel.runtime import (
    CsvBuilding,
    CsvFolderTransport,
    DeployConfig,
    DeployRuntime,
    SafetyConfig,
    load_package,
    run_loop,
)
from bsel.runtime.points import INPUT_RANGES, LOG_POINTS, LOG_REQUIRED, STATE_NAMES
from bsel.runtime.safety import limit_setpoint
from bsel.spaces import STATE_NAMES as SPACE_STATE_NAMES

T0 = dt.datetime(2017, 1, 3, 9, 0)
STEP = dt.timedelta(minutes=15)
ZONES = ("Core_mid", "Perimeter_bot_ZN_1")


def _points(k: int, zones=ZONES, **override) -> dict[str, float]:
    values = {"site/outdoor_temp_c": 8.0 + 0.1 * k, "site/direct_solar_w_m2": 150.0}
    for zone in zones:
        values |= {
            f"{zone}/zone_rh_pct": 35.0,
            f"{zone}/zone_temp_c": 21.0 + 0.05 * k,
            f"{zone}/occupied": 1.0,
            f"{zone}/building_min_fraction": 0.25,
        }
        if k > 0:
            values |= {
                f"{zone}/action": 0.4,
                f"{zone}/reheat_kwh": 0.5,
                f"{zone}/cooling_kwh": 0.0,
                f"{zone}/hvac_on": 1.0,
            }
    return values | override


def _runtime(package_zip, tmp_path, *, shadow=False, safety=None, zones=None):
    building = CsvBuilding(tmp_path / "points")
    config = DeployConfig(shadow=shadow, log_dir=tmp_path / "log", safety=safety or SafetyConfig())
    runtime = DeployRuntime(load_package(package_zip, zones), CsvFolderTransport(tmp_path / "points"), config)
    return runtime, building


def _direct(package_zip, zone: str, obs) -> float:
    """The zone's model run with onnxruntime directly, outside the runtime."""
    with zipfile.ZipFile(package_zip) as zf:
        entry = json.loads(zf.read("manifest.json"))["zones"][zone]
        session = ort.InferenceSession(zf.read(entry["file"]), providers=["CPUExecutionProvider"])
    return float(session.run(["action"], {"obs": np.asarray([obs], dtype=np.float32)})[0][0, 0])


def test_names_and_ranges_are_those_of_the_log_format():
    assert STATE_NAMES == SPACE_STATE_NAMES
    assert set(LOG_POINTS) <= set(COLUMN_BY_NAME)
    assert set(LOG_REQUIRED) == set(REQUIRED_COLUMNS) - {"timestamp", "zone", *STATE_NAMES}
    assert set(LOG_POINTS) - set(LOG_REQUIRED) == set(OPTIONAL_COLUMNS)
    for name, (low, high) in INPUT_RANGES.items():
        if name in COLUMN_BY_NAME:
            assert (COLUMN_BY_NAME[name].low, COLUMN_BY_NAME[name].high) == (low, high), name


def test_runtime_path_imports_no_torch(package_zip, tmp_path):
    """A fresh interpreter loads the package and runs steps on a CSV folder without importing torch."""
    child = textwrap.dedent(
        f"""
        import datetime as dt, sys
        from bsel.runtime import CsvBuilding, CsvFolderTransport, DeployConfig, DeployRuntime, load_package
        b = CsvBuilding({str(tmp_path / "p")!r})
        t0 = dt.datetime(2017, 1, 3, 9, 0)
        b.publish({_points(0)!r}, t0)
        rt = DeployRuntime(load_package({str(package_zip)!r}), CsvFolderTransport(b.folder),
                           DeployConfig(log_dir=b.folder / "log"))
        report = rt.step(t0)
        rt.close(t0 + dt.timedelta(minutes=15))
        assert all(z.command == "write" for z in report.zones.values()), report
        heavy = sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "pandas", "bsel.spaces"))
        assert not heavy and "bsel.spaces" not in sys.modules, heavy
        """
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr


def test_writes_the_models_actions_and_the_log(package_zip, tmp_path):
    runtime, building = _runtime(package_zip, tmp_path)
    for k in range(4):
        building.publish(_points(k), T0 + k * STEP)
        report = runtime.step(T0 + k * STEP)
        commands = building.commands()
        beat = building.heartbeat()
        assert beat["step"] == k and beat["mode"] == "live" and beat["held"] == list(ZONES)
        for zone in ZONES:
            obs = [8.0 + 0.1 * k, 150.0, 9.0, 35.0, 21.0 + 0.05 * k, 1.0]
            want = max(_direct(package_zip, zone, obs), 0.25)
            assert report.zones[zone].policy_action == _direct(package_zip, zone, obs)
            assert commands[zone] == report.zones[zone].setpoint == pytest.approx(want, abs=1e-12)
    runtime.close(T0 + 4 * STEP)
    assert building.commands() == dict.fromkeys(ZONES)  # released on exit
    log = pd.read_csv(tmp_path / "log" / "log.csv")
    assert list(log.columns) == [
        "timestamp",
        "zone",
        *STATE_NAMES,
        *LOG_REQUIRED,
        "x_mode",
        "x_command",
        "x_setpoint",
        "x_policy_action",
        "x_policy_id",
        "x_notes",
    ]
    assert len(log) == 3 * len(ZONES) and set(log["timestamp"]) == {
        "2017-01-03 09:00",
        "2017-01-03 09:15",
        "2017-01-03 09:30",
    }
    reads = pd.read_csv(tmp_path / "log" / "reads.csv")
    assert len(reads) == 4 * reads["point"].nunique()
    events = pd.read_csv(tmp_path / "log" / "events.csv", keep_default_na=False)
    assert list(events["event"]).count("write") == 4 * len(ZONES)
    assert list(events["event"]).count("release") == 2 * len(ZONES)  # at start and at stop
    assert events["event"].iloc[-1] == "stop"


def test_log_states_what_the_building_does_not_publish(package_zip, tmp_path):
    runtime, building = _runtime(package_zip, tmp_path)
    for k in range(3):
        values = {n: v for n, v in _points(k).items() if not n.endswith(("/reheat_kwh", "/cooling_kwh"))}
        building.publish(values, T0 + k * STEP)
        runtime.step(T0 + k * STEP)
    runtime.close(T0 + 3 * STEP)
    log = pd.read_csv(tmp_path / "log" / "log.csv")
    assert "reheat_kwh" not in log.columns and "action" in log.columns
    events = pd.read_csv(tmp_path / "log" / "events.csv", keep_default_na=False)
    (line,) = events.loc[events["event"] == "log-columns-absent", "detail"]
    assert "reheat_kwh, cooling_kwh" in line


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ({"Core_mid/zone_temp_c": 95.0}, "Core_mid/zone_temp_c: out of range \\(95 is above the maximum 70\\)"),
        ({"site/outdoor_temp_c": float("nan")}, "site/outdoor_temp_c: out of range \\(nan is not a finite number\\)"),
        ({"Core_mid/occupied": 3.0}, "Core_mid/occupied: out of range \\(3 is not 0 or 1\\)"),
        ({"Core_mid/building_min_fraction": 1.5}, "Core_mid/building_min_fraction: out of range"),
    ],
)
def test_out_of_range_input_hands_the_zone_back(package_zip, tmp_path, override, match):
    runtime, building = _runtime(package_zip, tmp_path)
    building.publish(_points(0), T0)
    assert runtime.step(T0).zones["Core_mid"].command == "write"
    building.publish(_points(1, **override), T0 + STEP)
    step = runtime.step(T0 + STEP)
    assert step.zones["Core_mid"].command == "release"
    assert re.search(match, step.zones["Core_mid"].notes), step.zones["Core_mid"].notes
    assert building.commands()["Core_mid"] is None
    site_point = any(name.startswith("site/") for name in override)  # every zone needs it
    assert (building.commands()["Perimeter_bot_ZN_1"] is None) == site_point
    runtime.close(T0 + 2 * STEP)


def test_missing_and_stale_inputs_and_resuming(package_zip, tmp_path):
    safety = SafetyConfig(resume_after_steps=2)
    runtime, building = _runtime(package_zip, tmp_path, safety=safety)
    building.publish(_points(0), T0)
    runtime.step(T0)
    # a point missing from the start: Perimeter's humidity never published in this folder
    values = {n: v for n, v in _points(1).items() if n != "Perimeter_bot_ZN_1/zone_rh_pct"}
    (tmp_path / "points" / "points.csv").unlink()
    fresh = CsvBuilding(tmp_path / "points")
    fresh.publish(values, T0 + STEP)
    step = runtime.step(T0 + STEP)
    assert step.zones["Perimeter_bot_ZN_1"].command == "release"
    assert step.zones["Perimeter_bot_ZN_1"].notes == "Perimeter_bot_ZN_1/zone_rh_pct: missing"
    assert step.zones["Core_mid"].command == "write"
    # a reading from the future (a clock problem) and an old one
    fresh.publish(_points(2) | {"Perimeter_bot_ZN_1/zone_rh_pct": 35.0}, T0 + 2 * STEP)
    fresh.publish({"Core_mid/zone_temp_c": 21.0}, T0 + 2 * STEP + dt.timedelta(minutes=5))
    step = runtime.step(T0 + 2 * STEP)
    assert "measured 300 s after now" in step.zones["Core_mid"].notes and step.zones["Core_mid"].command == "release"
    # Perimeter's inputs are good again, but it waits resume_after_steps steps before being taken again
    assert step.zones["Perimeter_bot_ZN_1"].command == "building"
    fresh.publish(_points(3), T0 + 3 * STEP)
    step = runtime.step(T0 + 3 * STEP)
    assert step.zones["Perimeter_bot_ZN_1"].command == "write"
    assert step.zones["Core_mid"].command == "building"
    runtime.close(T0 + 4 * STEP)


def test_the_points_file_unreadable_hands_every_zone_back(package_zip, tmp_path):
    runtime, building = _runtime(package_zip, tmp_path)
    building.publish(_points(0), T0)
    runtime.step(T0)
    (tmp_path / "points" / "points.csv").write_text("name;value\n")
    step = runtime.step(T0 + STEP)
    assert {s.command for s in step.zones.values()} == {"release"}
    events = pd.read_csv(tmp_path / "log" / "events.csv", keep_default_na=False)
    assert "expected the header point,value,timestamp" in " ".join(events["detail"])
    runtime.close(T0 + 2 * STEP)


def test_rate_limit_floor_and_box_limits(floored_zip, tmp_path):
    """Core_mid's floor 0.6 (manifest, also applied inside its model) holds its action up; a box limit of 0.5 on
    Perimeter caps it; then the rules on their own: rate limit, floor over rate limit, no safe value."""
    pkg = load_package(floored_zip)
    assert pkg.zones["Core_mid"].floor == 0.6 and pkg.zones["Perimeter_bot_ZN_1"].floor == 0.2
    safety = SafetyConfig(box_limits={"perimeter_bot_zn_1": (0.0, 0.5)})
    runtime, building = _runtime(floored_zip, tmp_path, safety=safety)
    building.publish(_points(0), T0)
    step = runtime.step(T0)
    core, perim = step.zones["Core_mid"], step.zones["Perimeter_bot_ZN_1"]
    assert core.policy_action == pytest.approx(0.6, abs=1e-7) and core.setpoint >= 0.6
    assert perim.policy_action > 0.5 and perim.setpoint == 0.5 and perim.notes == "clamped"
    # the building's own minimum, when published and higher, lifts the manifest's floor
    building.publish(_points(1, **{"Perimeter_bot_ZN_1/building_min_fraction": 0.45}), T0 + STEP)
    safety_box = runtime.step(T0 + STEP).zones["Perimeter_bot_ZN_1"]
    assert safety_box.setpoint == 0.5  # still capped by the box: 0.45 <= 0.5
    building.publish(_points(2, **{"Core_mid/building_min_fraction": 0.7}), T0 + 2 * STEP)
    lifted = runtime.step(T0 + 2 * STEP).zones["Core_mid"]
    assert lifted.setpoint == 0.7 and "floor" in lifted.notes
    runtime.close(T0 + 3 * STEP)
    # the rules themselves: (proposed, floor, last) -> (value, notes), limits 0.1-1, rate 0.1 per step
    cases = [
        ((0.9, 0.2, 0.5), (0.6, ["rate-limited"])),
        ((0.1, 0.45, 0.6), (0.5, ["rate-limited"])),
        ((0.1, 0.55, 0.8), (0.7, ["rate-limited"])),
        ((0.1, 0.75, 0.6), (0.75, ["rate-limited", "floor"])),  # the floor wins over the rate limit
        ((0.05, None, None), (0.1, ["clamped"])),
        ((0.3, 0.35, None), (0.35, ["floor"])),
    ]
    for (proposed, floor, last), (value, notes) in cases:
        got, why = limit_setpoint(proposed, low=0.1, high=1.0, floor=floor, last=last, max_step_change=0.1)
        assert got == pytest.approx(value, abs=1e-12) and why == notes, (proposed, floor, last)
    assert limit_setpoint(0.9, low=0.1, high=0.5, floor=0.6, last=None, max_step_change=0.1)[0] is None


def test_rate_limit_between_steps(package_zip, tmp_path):
    runtime, building = _runtime(package_zip, tmp_path, safety=SafetyConfig(max_step_change=0.001))
    building.publish(_points(0), T0)
    first = runtime.step(T0).zones["Core_mid"]
    # a sudden drop of the zone temperature: the policy's action moves (by 0.007), the setpoint by 0.001 at most
    building.publish(_points(1, **{"Core_mid/zone_temp_c": 15.0}), T0 + STEP)
    second = runtime.step(T0 + STEP).zones["Core_mid"]
    assert abs(second.policy_action - first.setpoint) > 0.005
    assert abs(second.setpoint - first.setpoint) == pytest.approx(0.001, abs=1e-12) and second.notes == "rate-limited"
    runtime.close(T0 + 2 * STEP)


def test_a_policy_error_hands_the_zone_back_for_good(package_zip, tmp_path):
    runtime, building = _runtime(package_zip, tmp_path)
    building.publish(_points(0), T0)
    runtime.step(T0)

    class Broken:
        def run(self, *_args, **_kw):
            raise RuntimeError("bad model")

    runtime.package._sessions["Core_mid"] = Broken()  # a model that fails at run time
    for k in (1, 2):
        building.publish(_points(k), T0 + k * STEP)
        step = runtime.step(T0 + k * STEP)
        assert step.zones["Core_mid"].command == ("release" if k == 1 else "building")
        assert "policy error" in step.zones["Core_mid"].notes and "bad model" in step.zones["Core_mid"].notes
        assert step.zones["Perimeter_bot_ZN_1"].command == "write"
    runtime.close(T0 + 3 * STEP)


def test_shadow_only_logs(package_zip, tmp_path):
    runtime, building = _runtime(package_zip, tmp_path, shadow=True, zones=["core_mid"])
    assert runtime.zones == ["Core_mid"]
    for k in range(2):
        building.publish(_points(k), T0 + k * STEP)
        assert runtime.step(T0 + k * STEP).zones["Core_mid"].command == "would-write"
    runtime.close(T0 + 2 * STEP)
    assert not (tmp_path / "points" / "setpoints.csv").exists()
    events = pd.read_csv(tmp_path / "log" / "events.csv", keep_default_na=False)
    assert {"would-write", "would-release"} <= set(events["event"]) and "write" not in set(events["event"])


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda m, z: m.update(format="bsel-export/0"), "field format: expected 'bsel-export/1'"),
        (lambda m, z: m.update(state_names=list(reversed(m["state_names"]))), "field state_names"),
        (lambda m, z: m["zones"]["Core_mid"].update(sha256="0" * 64), "differs from the manifest's"),
        (lambda m, z: m["zones"]["Core_mid"].update(file="policies/none.onnx"), "is not in the zip"),
        (lambda m, z: m["zones"]["Core_mid"].update(floor="high"), "zones.Core_mid.floor: expected a finite number"),
        (lambda m, z: m["action"].update(low=2.0), "field action"),
    ],
)
def test_bad_packages_are_refused(package_zip, tmp_path, mutate, match):
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(package_zip) as src, zipfile.ZipFile(bad, "w") as dst:
        manifest = json.loads(src.read("manifest.json"))
        mutate(manifest, src)
        for item in src.infolist():
            data = json.dumps(manifest).encode() if item.filename == "manifest.json" else src.read(item)
            dst.writestr(item, data)
    with pytest.raises(InputError, match=match):
        load_package(bad)


def test_package_and_option_errors(package_zip, tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load_package(tmp_path / "none.zip")
    (tmp_path / "x.zip").write_text("not a zip")
    with pytest.raises(InputError, match="not a readable zip"):
        load_package(tmp_path / "x.zip")
    with pytest.raises(InputError, match="zone 'Core_top' is not in the package; it has Core_mid, Perimeter_bot_ZN_1"):
        load_package(package_zip, ["Core_top"])
    with pytest.raises(InputError, match="max_step_change"):
        SafetyConfig(max_step_change=0.0)
    with pytest.raises(InputError, match="box_limits of zone 'Core_mid'"):
        SafetyConfig(box_limits={"Core_mid": (0.5, 0.2)})
    runtime, building = _runtime(package_zip, tmp_path)
    building.publish(_points(0), T0)
    runtime.step(T0)
    with pytest.raises(InputError, match="is not after the previous step"):
        runtime.step(T0)
    runtime.close(T0 + STEP)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_releases_every_zone(package_zip, tmp_path, sig):
    """``deploy`` in its own process on a 1-second interval; the signal stops it and every zone is released."""
    building = CsvBuilding(tmp_path / "points")
    now = dt.datetime.now(dt.UTC).replace(tzinfo=None) - dt.timedelta(seconds=time.timezone)
    building.publish(_points(0), now)
    child = textwrap.dedent(
        f"""
        from bsel.runtime import SafetyConfig, deploy
        deploy({str(package_zip)!r}, folder={str(tmp_path / "points")!r}, interval_s=1.0,
               safety=SafetyConfig(stale_after_steps=600))
        """
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen([sys.executable, "-c", child], env=env, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            commands = building.commands()
            if commands and all(v is not None for v in commands.values()):
                break
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.1)
        assert set(building.commands()) == set(ZONES) and None not in building.commands().values()
        proc.send_signal(sig)
        assert proc.wait(timeout=30) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert building.commands() == dict.fromkeys(ZONES)
    assert building.heartbeat()["stopped"] == f"signal {sig.name}"


@pytest.mark.parametrize(("tick_min", "want"), [(7, ["09:15", "09:30", "09:45"]), (20, ["09:15", "10:15", "11:00"])])
def test_run_loop_steps_on_the_quarter_hours(package_zip, tmp_path, tick_min, want):
    """A clock that advances ``tick_min`` minutes per reading: steps start on quarter hours; an overrun skips."""
    ticks = iter(dt.datetime(2017, 1, 3, 9, 7) + dt.timedelta(minutes=tick_min) * i for i in range(1000))
    runtime, building = _runtime(package_zip, tmp_path)
    assert run_loop(runtime, steps=3, clock=lambda: next(ticks), handle_signals=False) == 3
    events = pd.read_csv(tmp_path / "log" / "events.csv", keep_default_na=False)
    beats = events.loc[events["event"] == "heartbeat", "timestamp"]
    assert [t[11:16] for t in beats] == want
    assert ("overrun" in set(events["event"])) == (tick_min == 20)
    assert events["event"].iloc[-1] == "stop" and runtime.closed


def test_a_restart_appends_to_the_log_under_its_header(package_zip, tmp_path):
    for run in range(2):
        runtime, building = _runtime(package_zip, tmp_path)
        for k in range(3):
            values = _points(k)
            if run == 1:  # the second run's building publishes fewer log points: same columns all the same
                values = {n: v for n, v in values.items() if not n.endswith("/reheat_kwh")}
            building.publish(values, T0 + (3 * run + k) * STEP)
            runtime.step(T0 + (3 * run + k) * STEP)
        runtime.close(T0 + (3 * run + 3) * STEP)
    log = pd.read_csv(tmp_path / "log" / "log.csv")
    assert len(log) == 2 * 2 * len(ZONES) and "reheat_kwh" in log.columns
    assert log["reheat_kwh"].isna().sum() == 2 * len(ZONES)  # blank where the point was not published
    assert (log["zone_temp_c"] > 20).all()


def test_deploy_entry_errors(package_zip, tmp_path):
    from bsel.runtime import deploy

    with pytest.raises(InputError, match="the csv transport needs --folder"):
        deploy(package_zip)
    with pytest.raises(InputError, match="transport must be 'csv' or 'bacnet', got 'modbus'"):
        deploy(package_zip, transport="modbus")
    with pytest.raises(InputError, match="the bacnet transport needs --bacnet-map"):
        deploy(package_zip, transport="bacnet")
    with pytest.raises(InputError, match="the CSV folder does not exist"):
        deploy(package_zip, folder=tmp_path / "nowhere")
    with pytest.raises(InputError, match="interval_s must be > 0"):
        deploy(package_zip, folder=tmp_path, interval_s=0)
