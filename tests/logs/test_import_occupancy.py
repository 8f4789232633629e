"""Occupancy from the model's schedules when the export trends no occupancy point: the schedule rules on known
days, and an import of a simulated B_SF day without its occupancy points gives the simulated occupancy."""

from __future__ import annotations

import csv
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bsel.buildings import get_building
from bsel.logs import LogTable
from bsel.logs.errors import TrendImportError
from bsel.logs.generate import ExplorationController, records_to_log_frame
from bsel.logs.importer import ImportConfig, import_trends
from bsel.sim import PatchOptions, build_runner
from bsel.sim.schedules import zone_occupancy

sys.path.insert(0, str(Path(__file__).parent))
from test_import_errors import records  # noqa: E402
from trend_export import TZ, export_trends  # noqa: E402

ABSENT = ("district_heating", "district_cooling", "other_fuels")


@pytest.fixture(scope="module")
def model():
    return get_building("B_SF").load()


def _without_occupancy(files: list[Path], pmap: Path) -> None:
    """Drop the ``/OCC`` points from a wide export and its map."""
    frame = pd.read_csv(files[0], dtype=str, keep_default_na=False)
    frame.drop(columns=[c for c in frame.columns if c.endswith("/OCC")]).to_csv(files[0], index=False)
    rows = [r for r in csv.DictReader(pmap.open()) if not r["point"].endswith("/OCC")]
    with pmap.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def _hours(occupied: np.ndarray, stamps: pd.DatetimeIndex) -> list[str]:
    return [f"{t:%H:%M}" for t, o in zip(stamps, occupied, strict=True) if o]


def test_schedule_rules_on_known_days(model):
    """B_SF's BLDG_OCC_SCH_wo_SB: weekdays above 0 from 06:00 to 24:00, Sundays and holidays 06:00-18:00; a step
    holds the value in effect at its start (that of the hour ending there). Perimeter_mid_ZN_2's w_SB schedule is 0
    from 10:00 to 11:00."""
    zones = model.zone_names
    core, sb = zones.index("Core_mid"), zones.index("Perimeter_mid_ZN_2")
    monday = pd.date_range("2024-07-01", periods=96, freq="15min")
    holiday = pd.date_range("2024-07-04", periods=96, freq="15min")  # a Thursday, Independence Day
    occ = zone_occupancy(model, monday.append(holiday)).occupied
    day = [f"{t:%H:%M}" for t in monday]
    assert _hours(occ[:96, core], monday) == day[25:]  # 00:00 holds Sunday's last hour (0), 06:15 the 0.1 of 6-7
    assert _hours(occ[96:, core], holiday) == ["00:00"] + day[25:73]  # Wednesday's last hour is 0.05
    assert "10:15" not in _hours(occ[:96, sb], monday) and "10:00" in _hours(occ[:96, sb], monday)
    assert zone_occupancy(model, monday).schedules["Perimeter_mid_ZN_2"] == ["BLDG_OCC_SCH_w_SB"]


def test_unsupported_schedule_is_an_error_naming_it(model, tmp_path):
    epjson = model.copy_epjson()
    epjson["Schedule:File"] = {"BLDG_OCC_SCH_wo_SB": epjson["Schedule:Compact"].pop("BLDG_OCC_SCH_wo_SB")}
    odd = dataclasses.replace(model, epjson=epjson)
    files, pmap = export_trends(records(model, "2017-01-10 00:00", 8), model, "wide", tmp_path)
    _without_occupancy(files, pmap)
    with pytest.raises(
        TrendImportError,
        match=r"column 'People': no occupancy point and .*'BLDG_OCC_SCH_wo_SB' is a "
        r"Schedule:File, which bsel does not evaluate",
    ):
        import_trends(files, pmap, odd, ImportConfig(TZ, absent_carriers=ABSENT))


@pytest.mark.slow
@pytest.mark.parametrize("start", ["03-12", "03-13"])  # a Sunday, a Monday
def test_occupancy_from_schedules_is_the_simulated_one(model, start, tmp_path):
    spec = get_building("B_SF")
    recs = build_runner(spec, PatchOptions(start=start, days=1)).run(ExplorationController(0.2, 1)).records
    native = LogTable.from_frame(records_to_log_frame(recs), zones=model.zone_names).frame
    files, pmap = export_trends(recs, model, "wide", tmp_path)
    _without_occupancy(files, pmap)
    result = import_trends(files, pmap, model, ImportConfig(TZ, absent_carriers=ABSENT))
    got = result.logs[0].frame
    assert list(got["zone"]) == list(native["zone"])
    # every step but the run's first, where EnergyPlus still holds its warm-up day's last value
    later = pd.to_datetime(got["timestamp"]) > pd.to_datetime(got["timestamp"]).min()
    assert (got.loc[later, "occupied"].to_numpy() == native.loc[later, "occupied"].to_numpy()).all()
    assert 0 < got.loc[later, "occupied"].sum() < later.sum()
    rule = next(c for c in result.report.columns if c.column == "occupied")
    assert rule.rule.startswith("from the model's schedules") and "BLDG_OCC_SCH_w_SB" in rule.rule
    assert rule.points == {}


def test_one_zone_without_occupancy_point(model, tmp_path):
    """Only Core_mid lacks its point: it takes the schedule, the other zones keep their points (all 1 here)."""
    files, pmap = export_trends(records(model, "2017-01-10 00:00", 96), model, "wide", tmp_path)  # a Tuesday
    frame = pd.read_csv(files[0], dtype=str, keep_default_na=False)
    frame.drop(columns=[c for c in frame.columns if c.endswith("/Core_mid/OCC")]).to_csv(files[0], index=False)
    rows = [r for r in csv.DictReader(pmap.open()) if not r["point"].endswith("/Core_mid/OCC")]
    with pmap.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    result = import_trends(files, pmap, model, ImportConfig(TZ, absent_carriers=ABSENT))
    table = result.logs[0]
    stamps = pd.DatetimeIndex(pd.to_datetime(table.zone_frame("Core_mid")["timestamp"]))
    want = zone_occupancy(model, stamps).occupied[:, model.zone_names.index("Core_mid")]
    assert list(table.zone_frame("Core_mid")["occupied"]) == list(want.astype(int))
    assert (table.zone_frame("Core_top")["occupied"] == 1).all()
    rule = next(c for c in result.report.columns if c.column == "occupied")
    assert rule.rule.startswith("occupancy point") and rule.rule.endswith("for Core_mid")
    assert "Core_mid" not in rule.points and "Core_top" in rule.points
