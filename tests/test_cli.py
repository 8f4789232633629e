"""The command line on real data: buildings, logs generate (real EnergyPlus, 1 day) and logs check."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from typer.testing import CliRunner

from bsel.cli import app
from bsel.logs import load_logs

runner = CliRunner()


def test_buildings_lists_the_four_bundled_buildings():
    result = runner.invoke(app, ["buildings", "--json"])
    assert result.exit_code == 0, result.output
    data = {b["key"]: b for b in json.loads(result.output)}
    assert set(data) == {"A", "B_Denver", "B_SF", "C"}
    assert data["C"]["zones"] == 22 and data["B_SF"]["north_axis_deg"] == 45


def test_generate_then_check_logs_with_exploration(tmp_path):
    out = tmp_path / "logs.csv"
    result = runner.invoke(
        app,
        [
            "logs",
            "generate",
            "B_Denver",
            "--start",
            "01-10",
            "--days",
            "1",
            "--explore",
            "0.05",
            "--seed",
            "3",
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    sidecar = json.loads(out.with_suffix(".json").read_text())
    expected = f"bsel logs generate B_Denver --start 01-10 --days 1 --out {out} --explore 0.05 --seed 3"
    assert sidecar["command"] == expected
    assert sidecar["rows"] == 96 * 15 and sidecar["explore_band"] == 0.05
    table = load_logs(out, zones=None)
    on = table.frame[table.frame["hvac_on"] == 1]
    core_mid = on[on["zone"] == "Core_mid"]["action"]
    assert core_mid.between(0.256 - 0.05 - 1e-6, 0.256 + 0.05 + 1e-6).all() and core_mid.std() > 0.01
    check = runner.invoke(app, ["logs", "check", str(out), "--building", "B_Denver"])
    assert check.exit_code == 0, check.output
    assert json.loads(check.output)["rows"] == 96 * 15


def test_logs_check_reports_errors_with_exit_status_1(tmp_path):
    frame = pd.read_csv("sample_logs/B_Denver_jan.csv", nrows=200)
    frame.loc[17, "zone_rh_pct"] = 104.2
    bad = tmp_path / "bad.csv"
    frame.to_csv(bad, index=False)
    result = runner.invoke(app, ["logs", "check", str(bad), "--building", "B_Denver"])
    assert result.exit_code == 1
    assert "bad.csv" in result.output and "zone_rh_pct" in result.output and "104.2" in result.output


def test_unknown_zone_for_the_chosen_building(tmp_path):
    result = runner.invoke(app, ["logs", "check", "sample_logs/B_Denver_jan.csv", "--building", "C"])
    assert result.exit_code == 1
    assert "Core_mid" in result.output


def test_unknown_building_is_a_clear_error():
    result = runner.invoke(app, ["logs", "check", "sample_logs/B_Denver_jan.csv", "--building", "Z"])
    assert result.exit_code == 2 and "unknown building" in result.output  # 2: bad input


@pytest.mark.parametrize(
    "command",
    [
        ["logs", "check", "sample_logs/B_SF_jan.csv"],
        ["logs", "generate", "--days", "1"],
        ["baseline", "--days", "1"],
        ["energy-check", "--days", "1"],
        ["rank", "sample_logs/B_SF_jan.csv"],
    ],
)
def test_a_file_that_is_not_a_model_gets_the_same_error_everywhere(tmp_path, command):
    from bsel.buildings.registry import pyenergyplus_data_dir

    bad = tmp_path / "notes.idf"
    bad.write_text("this is not a model\n")
    weather = pyenergyplus_data_dir() / "weather" / "USA_CO_Denver-Aurora-Buckley.AFB.724695_TMY3.epw"
    where = ["-b", str(bad)] if command[0] not in ("logs",) or command[1] == "check" else [str(bad)]
    args = [*command, *where, "--weather", str(weather)]
    if command[:2] == ["logs", "generate"]:
        args += ["--out", str(tmp_path / "x.csv")]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert "notes.idf: not an EnergyPlus model" in result.output and "Traceback" not in result.output


def test_logs_of_another_building_warn_and_old_logs_need_a_thesis_objective(tmp_path):
    # the sidecar of B_Denver's logs names B_Denver's weather: used for B_SF (same zones), bsel says so
    result = runner.invoke(app, ["logs", "check", "sample_logs/B_Denver_jan.csv", "--building", "B_SF"])
    assert "B_Denver_jan.csv was generated for B_Denver" in result.output
    # logs without the zones' energy shares (written before they existed) cannot be scored by `site`
    frame = pd.read_csv("sample_logs/B_SF_jan.csv", nrows=15 * 96 * 2)
    old = tmp_path / "old.csv"
    frame[[c for c in frame.columns if not c.startswith("zone_") or c in ("zone_temp_c", "zone_rh_pct")]].to_csv(
        old, index=False
    )
    result = runner.invoke(app, ["rank", str(old), "-b", "B_SF", "--method", "ipw", "--zone", "Core_mid"])
    assert result.exit_code == 2 and "zone_electricity_kwh" in result.output and "Traceback" not in result.output
    result = runner.invoke(
        app, ["rank", str(old), "-b", "B_SF", "--method", "ipw", "--zone", "Core_mid", "--objective", "heating"]
    )
    assert result.exit_code == 0, result.output


def test_logs_import_writes_a_point_map_template_and_asks_for_the_map(tmp_path):
    out = tmp_path / "map.csv"
    result = runner.invoke(app, ["logs", "import", "-b", "B_SF", "--template", "--out", str(out)])
    assert result.exit_code == 0, result.output
    template = pd.read_csv(out)
    assert {"point", "zone", "role", "unit"} <= set(template.columns)
    from bsel.buildings import get_building

    assert set(get_building("B_SF").load().zone_names) <= set(template["zone"].dropna())  # and the air loops' rows
    trends = tmp_path / "trends.csv"
    trends.write_text("Timestamp,AHU-1/VAV-1/ZN-T\n2017-01-10 00:00,70.1\n")
    result = runner.invoke(app, ["logs", "import", str(trends), "-b", "B_SF", "--out", str(tmp_path / "l.csv")])
    assert result.exit_code == 2 and "--map" in result.output


def test_deploy_refuses_a_package_that_is_not_one(tmp_path):
    bad = tmp_path / "selection.zip"
    bad.write_bytes(b"not a zip")
    result = runner.invoke(app, ["deploy", str(bad), "--folder", str(tmp_path), "--steps", "1", "--shadow"])
    assert result.exit_code == 2, result.output
    assert "selection.zip" in result.output and "Traceback" not in result.output
