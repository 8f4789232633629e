"""A simulated run exported as a BMS trend export (three layouts, US units, DST local time, 5-minute samples)
imports back to the simulated logs, and the selection on both is the same."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bsel.buildings import get_building
from bsel.logs import LogTable
from bsel.logs.generate import ExplorationController, records_to_log_frame
from bsel.logs.importer import ImportConfig, import_trends
from bsel.sim import PatchOptions, build_runner

sys.path.insert(0, str(Path(__file__).parent))
from trend_export import TZ, export_trends  # noqa: E402

#: B_SF has no district heating or cooling and no other fuels: stated absent, as an engineer would.
ABSENT = ("district_heating", "district_cooling", "other_fuels")
ZONES = ("Core_mid", "Perimeter_mid_ZN_1")


@pytest.fixture(scope="module")
def run():
    """Two days of B_SF across the spring DST shift (2017-03-12 02:00 local), explored controller."""
    spec = get_building("B_SF")
    model = spec.load()
    records = build_runner(spec, PatchOptions(start="03-11", days=2)).run(ExplorationController(0.2, 1)).records
    native = LogTable.from_frame(records_to_log_frame(records), zones=model.zone_names)
    return spec, model, records, native


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["wide", "long", "per_point"])
def test_roundtrip_columns_and_selection(run, layout, tmp_path):
    spec, model, records, native = run
    files, pmap = export_trends(records, model, layout, tmp_path)
    result = import_trends(files, pmap, model, ImportConfig(TZ, absent_carriers=ABSENT))
    assert len(result.logs) == 1 and result.report.segments[0][2] == 192  # 2 days, no step lost at DST
    got, want = result.logs[0].frame, native.frame
    assert list(got["timestamp"]) == list(want["timestamp"]) and list(got["zone"]) == list(want["zone"])
    for col in want.columns[2:]:
        # float64 unit conversions (degF, CFM, kBtu) and differences of cumulative meter readings near 1000 kWh:
        # errors of a few ulps of the values involved, far below 1e-9 in any of these units on any CPU
        np.testing.assert_allclose(
            got[col].to_numpy(float), want[col].to_numpy(float), rtol=1e-9, atol=1e-9, err_msg=col
        )
    assert (got["x_filled"] == "").all() and (got["x_spread"] == "").all()
    report = json.loads(result.report.to_json())
    assert {c["column"] for c in report["columns"]} >= set(want.columns[2:])
    written = result.write(tmp_path / "out" / "imported.csv")
    assert [p.name for p in written] == ["imported.csv", "imported.import.json"]

    from bsel.policies.sets import load_library_sets
    from bsel.selection import SelectionConfig, select

    library = load_library_sets(["site"])
    kw = dict(zones=list(ZONES), building="B_SF", created_utc="t", code_version="v")
    a = select(library, native, SelectionConfig(), **kw)
    b = select(library, result.logs[0], SelectionConfig(), **kw)
    assert a.assignment() == b.assignment()
    for z in ZONES:
        np.testing.assert_allclose(a.zones[z].representative_scores, b.zones[z].representative_scores, rtol=1e-6)


@pytest.mark.slow
def test_fallback_dst_with_offsets_and_spread_gas(run, tmp_path):
    """The same run stamped as if it were November (the repeated hour, written with UTC offsets) imports; gas
    read hourly is spread evenly over its 4 steps and flagged, keeping the total."""
    spec, model, records, native = run
    shifted = records.copy()
    shifted["timestamp"] = pd.to_datetime(shifted["timestamp"]) + (
        pd.Timestamp("2017-11-04") - pd.Timestamp("2017-03-11")
    )
    files, pmap = export_trends(shifted, model, "long", tmp_path)
    frame = pd.read_csv(files[0])
    gas = frame["point"] == "MAIN/GAS-KBTU"
    hourly = gas & ~frame["timestamp"].str[14:16].eq("00")
    frame.loc[~hourly].to_csv(files[0], index=False)
    result = import_trends(files, pmap, model, ImportConfig(TZ, absent_carriers=ABSENT))
    table = result.logs[0].frame
    assert result.report.segments[0][2] == 192
    spread = table["x_spread"].str.contains("zone_natural_gas_kwh")
    assert spread.all()
    np.testing.assert_allclose(
        table["zone_natural_gas_kwh"].sum(), native.frame["zone_natural_gas_kwh"].sum(), rtol=1e-9
    )
    np.testing.assert_allclose(table["zone_temp_c"].to_numpy(), native.frame["zone_temp_c"].to_numpy(), atol=1e-9)
