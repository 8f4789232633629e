"""Malformed trend exports and point maps: each gives one TrendImportError naming file, line and field; gaps
filled or splitting the logs; the template and suggestions; units by pint."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bsel.buildings import get_building
from bsel.energy import CARRIER_GROUPS, group_column
from bsel.errors import InputError
from bsel.logs.errors import TrendImportError
from bsel.logs.importer import ImportConfig, import_trends
from bsel.logs.pointmap import point_map_template, read_point_map, suggest_points, write_point_map_template
from bsel.logs.units import UnitError, convert

sys.path.insert(0, str(Path(__file__).parent))
from trend_export import TZ, export_trends  # noqa: E402

ABSENT = ("district_heating", "district_cooling", "other_fuels")


@pytest.fixture(scope="module")
def model():
    return get_building("B_SF").load()


def records(model, start: str, steps: int) -> pd.DataFrame:
    """Runner-like records of every zone (standard time), smooth made-up values; no simulation needed here."""
    stamps = pd.date_range(start, periods=steps, freq="15min")
    zones = model.zone_names
    k = np.repeat(np.arange(steps), len(zones))
    frame = pd.DataFrame({"timestamp": np.repeat(stamps.values, len(zones)), "zone": np.tile(zones, steps)})
    frame["outdoor_temp_c"] = 10.0 + 0.1 * k
    frame["direct_solar_w_m2"] = 0.0
    frame["hour"] = np.repeat(stamps.hour.values, len(zones))
    frame["zone_rh_pct"] = 40.0
    frame["zone_temp_c"] = 21.0 + 0.01 * k
    frame["occupied"] = 1
    frame["action"] = 0.3
    frame["reheat_kwh"] = 0.1
    frame["cooling_kwh"] = 0.2
    frame["hvac_on"] = 1
    frame["fan_kwh"] = 0.05
    frame["heating_setpoint_c"] = 21.0
    frame["cooling_setpoint_c"] = 24.0
    frame["supply_air_kg_s"] = 0.3
    for g in CARRIER_GROUPS:
        frame[group_column(g)] = 0.4 if g == "electricity" else 0.0
    return frame


def do_import(files, pmap, model, **kw):
    return import_trends(files, pmap, model, ImportConfig(TZ, absent_carriers=ABSENT, **kw))


def edit_map(pmap: Path, point_suffix: str, **changes) -> int:
    """Change the fields of the map row whose point ends with ``point_suffix``; returns its CSV line."""
    rows = list(csv.DictReader(pmap.open()))
    for i, row in enumerate(rows):
        if row["point"].endswith(point_suffix):
            if changes.get("drop"):
                del rows[i]
            else:
                row.update(changes)
            break
    with pmap.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    return i + 2


@pytest.fixture
def wide(model, tmp_path):
    files, pmap = export_trends(records(model, "2017-01-10 00:00", 8), model, "wide", tmp_path)
    return files[0], pmap


def test_valid_export_imports(model, wide):
    table = do_import([wide[0]], wide[1], model).logs[0]
    assert table.n_rows == 8 * 15
    np.testing.assert_allclose(table.frame["reheat_kwh"], 0.1, rtol=1e-9)  # the formula inverted by the export
    np.testing.assert_allclose(table.frame["action"], 0.3, rtol=1e-12)


def test_unknown_point(model, wide):
    frame = pd.read_csv(wide[0], dtype=str, keep_default_na=False)
    frame["AHU-9/VAV-1/ZN-T"] = "70"
    frame.to_csv(wide[0], index=False)
    with pytest.raises(
        TrendImportError, match=r"trends\.csv, line 1, column 'AHU-9/VAV-1/ZN-T': point .* not in the point map"
    ):
        do_import([wide[0]], wide[1], model)


def test_unit_not_a_flow(model, wide):
    line = edit_map(wide[1], "Core_mid/FLOW", unit="degF")
    with pytest.raises(TrendImportError, match=rf"points\.csv, line {line}, column 'unit': 'degF' is not a flow"):
        do_import([wide[0]], wide[1], model)


def test_timestamps_backwards(model, wide):
    lines = wide[0].read_text().splitlines()
    lines[3], lines[4] = lines[4], lines[3]
    wide[0].write_text("\n".join(lines) + "\n")
    with pytest.raises(TrendImportError, match=r"trends\.csv, line 5, column 'timestamp': point .* goes backwards"):
        do_import([wide[0]], wide[1], model)


def test_dst_repeated_hour_without_offsets(model, tmp_path):
    # standard time 00:00-02:00 on 2017-11-05 is local 01:00 PDT ... 01:00 PST ...: the hour 01:00-02:00 twice
    files, pmap = export_trends(records(model, "2017-11-05 00:00", 8), model, "wide", tmp_path)
    with pytest.raises(
        TrendImportError, match=r"trends\.csv, line 2, column 'Timestamp': 2017-11-05 01:00 falls in the hour"
    ):
        do_import(files, pmap, model)


def test_dst_skipped_hour(model, wide):
    text = wide[0].read_text().replace("2017-01-10 00:30", "2017-03-12 02:30", 1)
    wide[0].write_text(text)
    with pytest.raises(
        TrendImportError, match=r"trends\.csv, line 8, column 'Timestamp': 2017-03-12 02:30 does not exist"
    ):
        do_import([wide[0]], wide[1], model)


def test_zone_the_model_lacks(model, wide):
    line = edit_map(wide[1], "Core_mid/ZN-T", zone="Core_Middle")
    with pytest.raises(
        TrendImportError,
        match=rf"points\.csv, line {line}, column 'zone': zone 'Core_Middle' .* did you mean 'Core_mid'",
    ):
        do_import([wide[0]], wide[1], model)


def test_missing_required_role(model, wide):
    edit_map(wide[1], "Core_mid/ZN-RH", drop=True)
    frame = pd.read_csv(wide[0], dtype=str, keep_default_na=False)
    frame.drop(columns=[c for c in frame.columns if c.endswith("Core_mid/ZN-RH")]).to_csv(wide[0], index=False)
    with pytest.raises(
        TrendImportError,
        match=r"points\.csv, column 'role': no point of role 'zone_rh' for zone 'Core_mid': zone_rh_pct",
    ):
        do_import([wide[0]], wide[1], model)


def test_non_numeric_value(model, wide):
    frame = pd.read_csv(wide[0], dtype=str, keep_default_na=False)
    col = next(c for c in frame.columns if c.endswith("Core_mid/ZN-T"))
    frame.loc[1, col] = "70,5"
    frame.to_csv(wide[0], index=False)
    with pytest.raises(TrendImportError, match=rf"trends\.csv, line 3, column '{col}': '70,5' is not a number"):
        do_import([wide[0]], wide[1], model)


def test_unknown_role(model, wide):
    line = edit_map(wide[1], "Core_mid/ZN-T", role="zone_temperature")
    with pytest.raises(
        TrendImportError,
        match=rf"line {line}, column 'role': 'zone_temperature' is not a role; did you mean 'zone_temp'",
    ):
        do_import([wide[0]], wide[1], model)


def test_mapped_point_not_exported(model, wide):
    frame = pd.read_csv(wide[0], dtype=str, keep_default_na=False)
    frame.drop(columns=["OAT"]).to_csv(wide[0], index=False)
    with pytest.raises(
        TrendImportError, match=r"points\.csv, line 2, column 'point': point 'OAT' is in none of the export files"
    ):
        do_import([wide[0]], wide[1], model)


def test_cumulative_meter_falls(model, wide):
    frame = pd.read_csv(wide[0], dtype=str, keep_default_na=False)
    frame.loc[5, "MAIN/ELEC-KWH"] = "1.0"
    frame.to_csv(wide[0], index=False)
    with pytest.raises(
        TrendImportError, match=r"trends\.csv, line 7, column 'MAIN/ELEC-KWH': the cumulative meter reading falls"
    ):
        do_import([wide[0]], wide[1], model)


def test_long_unit_contradicts_map(model, tmp_path):
    files, pmap = export_trends(records(model, "2017-01-10 00:00", 4), model, "long", tmp_path)
    edit_map(pmap, "OAT", unit="degC")
    with pytest.raises(
        TrendImportError,
        match=r"trends_long\.csv, line \d+, column 'unit': point 'OAT' is exported in 'degF' but the point map says 'degC'",  # noqa: E501
    ):
        do_import(files, pmap, model)


def test_min_flow_setpoint_needs_design_max(model, wide):
    line = edit_map(wide[1], "Core_mid/FLOW-MIN-SP", design_max="")
    with pytest.raises(TrendImportError, match=rf"line {line}, column 'design_max'"):
        do_import([wide[0]], wide[1], model)


def test_errors_are_input_errors(model, wide):
    edit_map(wide[1], "Core_mid/FLOW", unit="degF")
    with pytest.raises(InputError):
        do_import([wide[0]], wide[1], model)


def _blank(path: Path, point_suffix: str, rows: slice) -> None:
    frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    frame.loc[rows, [c for c in frame.columns if c.endswith(point_suffix)]] = ""
    frame.to_csv(path, index=False)


def test_short_gap_filled_and_flagged(model, tmp_path):
    files, pmap = export_trends(records(model, "2017-01-10 00:00", 12), model, "wide", tmp_path)
    _blank(files[0], "Core_mid/ZN-T", slice(9, 14))  # samples 00:45-01:05 gone: steps 00:45 and 01:00 (30 min)
    result = do_import(files, pmap, model)
    assert len(result.logs) == 1
    core = result.logs[0].zone_frame("Core_mid")
    assert list(core["x_filled"] != "") == [False] * 3 + [True] * 2 + [False] * 7
    np.testing.assert_allclose(core["zone_temp_c"], 21.0 + 0.01 * np.arange(12), atol=1e-9)  # linear in time
    assert [g.action for g in result.report.gaps] == ["filled (linear)"]


def test_long_gap_splits_the_logs(model, tmp_path):
    files, pmap = export_trends(records(model, "2017-01-10 00:00", 16), model, "wide", tmp_path)
    _blank(files[0], "Core_mid/ZN-T", slice(12, 24))  # steps 01:00-01:45: an hour, longer than 30 minutes
    result = do_import(files, pmap, model)
    assert [s[2] for s in result.report.segments] == [4, 8]
    assert result.report.gaps[0].action == "not filled: logs split"
    assert "2017-01-10 01:00 to 2017-01-10 02:00 (4 steps) not filled: logs split" in result.report.to_text()


def test_template_and_suggestions(model, tmp_path):
    rows = point_map_template(model)
    assert len(rows) == 7 + 4 * len(model.air_loops) + 10 * len(model.zone_names)
    points = ["PACU_VAV_mid/Core_mid/ZN-T", "PACU_VAV_mid/SF-S", "OAT", "AHU-1/VAV-2-14/DA-T", "NOISE"]
    guessed = {s.point: (s.role, s.target) for s in suggest_points(points, model)}
    assert guessed["PACU_VAV_mid/Core_mid/ZN-T"] == ("zone_temp", "Core_mid")
    assert guessed["PACU_VAV_mid/SF-S"] == ("fan_status", "PACU_VAV_mid")
    assert guessed["OAT"] == ("outdoor_temp", "")
    assert guessed["AHU-1/VAV-2-14/DA-T"][0] == "discharge_temp" and "NOISE" not in guessed
    out = write_point_map_template(model, tmp_path / "map.csv", points)
    pmap = read_point_map(out, model)  # rows left without a point are skipped; the filled suggestions check
    assert {p.point for p in pmap.points} == set(guessed) - {"AHU-1/VAV-2-14/DA-T"}


def test_units_by_pint():
    np.testing.assert_allclose(convert([1000.0], "CFM", "m**3/s", "a flow"), [0.471947443], rtol=1e-9)
    np.testing.assert_allclose(convert([32.0, 212.0], "°F", "degC", "a temperature"), [0.0, 100.0], atol=1e-12)
    np.testing.assert_allclose(
        convert([1.0], "kBtu/hr", "kW", "a power"), [1.055056 / 3.6], rtol=1e-9
    )  # pint's Btu: 1055.056 J
    with pytest.raises(UnitError, match="'kW' is not a flow"):
        convert([1.0], "kW", "m**3/s", "a flow")
    with pytest.raises(UnitError, match="not a unit pint can read"):
        convert([1.0], "furlongs per fortnight per bogus", "m**3/s", "a flow")
