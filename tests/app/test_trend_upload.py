"""The Logs page's trend import under AppTest: a synthetic export of the 15 zones becomes the session's logs with
its provenance table; a malformed one shows the file, line and column and keeps the logs; the point-map template
has one row per zone and role, with the export's points filled in."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pandas as pd
import pytest

from bsel.buildings import get_building
from bsel.logs.pointmap import ROLES
from tests.app.test_pages import _app, _clean, env  # noqa: F401 - env: the app's library and store
from tests.logs.test_import_errors import records
from tests.logs.trend_export import TZ, export_trends

pytestmark = pytest.mark.usefixtures("env")
ABSENT = ("district_heating", "district_cooling", "other_fuels")


@pytest.fixture(scope="module")
def export(tmp_path_factory):
    """A wide export of one synthetic day of every zone of the default building (B_Denver: the medium office,
    the same zones as B_SF) without its occupancy points, and its point map."""
    model = get_building("B_Denver").load()
    folder = tmp_path_factory.mktemp("trends")
    files, pmap = export_trends(records(model, "2017-01-10 00:00", 96), model, "wide", folder)
    frame = pd.read_csv(files[0], dtype=str, keep_default_na=False)
    frame.drop(columns=[c for c in frame.columns if c.endswith("/OCC")]).to_csv(files[0], index=False)
    rows = [r for r in csv.DictReader(pmap.open()) if not r["point"].endswith("/OCC")]
    out = io.StringIO()
    w = csv.DictWriter(out, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return model, files[0].read_bytes(), out.getvalue().encode()


def _upload(at, trends: bytes, pmap: bytes):
    at.file_uploader(key="trend_upload").set_value([("trends.csv", trends, "text/csv")])
    at.file_uploader(key="trend_map_upload").set_value(("points.csv", pmap, "text/csv"))
    at.selectbox(key="trend_tz").set_value(TZ)
    at.multiselect(key="trend_absent").set_value(list(ABSENT))
    return at.run()


@pytest.mark.slow
def test_trend_import_makes_the_session_logs(export):
    model, trends, pmap = export
    at = _app()
    at.switch_page("pages/logs.py").run()
    _upload(at, trends, pmap)
    at.button(key="trend_import").click().run()
    _clean(at, "after the trend import")
    choice = at.session_state["bsel_logs"]
    assert choice.origin == "upload" and choice.label == "trends (imported)"
    assert Path(choice.sources[0].path).parent.parent == Path(at.session_state["bsel_session_dir"]) / "logs"
    assert at.metric[0].value == "15" and at.metric[2].value == f"{96 * 15:,}"
    assert any("Imported the trend export" in s.value for s in at.success)
    prov = next(d.value for d in at.dataframe if "made from" in d.value.columns).set_index("column")
    assert prov.loc["occupied", "made from"].startswith("from the model's schedules")
    assert "ZN-T" in prov.loc["zone_temp_c", "points"]
    segments = next(d.value for d in at.dataframe if "first step" in d.value.columns)
    assert list(segments["steps"]) == [96]
    at.switch_page("pages/selection.py").run()
    _clean(at, "selection on the imported logs")


def test_malformed_export_shows_file_line_and_column(export):
    model, trends, pmap = export
    lines = trends.decode().splitlines()
    cells = lines[6].split(",")
    cells[1] = "n/a"
    lines[6] = ",".join(cells)
    column = lines[0].split(",")[1]
    at = _app()
    at.switch_page("pages/logs.py").run()
    before = at.session_state["bsel_logs"]
    _upload(at, "\n".join(lines).encode(), pmap)
    at.button(key="trend_import").click().run()
    assert not at.exception
    errors = " ".join(e.value for e in at.error)
    assert f"trends.csv, line 7, column '{column}'" in errors and "not imported" in errors
    assert "Traceback" not in errors
    assert at.session_state["bsel_logs"] == before  # nothing stored is lost


def test_template_download_one_row_per_zone_and_role(export):
    model, trends, _pmap = export
    at = _app()
    at.switch_page("pages/logs.py").run()
    at.file_uploader(key="trend_upload").set_value([("trends.csv", trends, "text/csv")])
    at.selectbox(key="trend_tz").set_value(TZ).run()
    at.button(key="trend_template").click().run()
    _clean(at, "template")
    data, why = at.session_state["bsel_trend_template"]
    assert why is None
    rows = pd.read_csv(io.BytesIO(data), dtype=str, keep_default_na=False)
    zone_roles = [r.name for r in ROLES if r.scope == "zone"]
    per_zone = rows[rows["role"].isin(zone_roles)]
    assert len(per_zone) == len(model.zone_names) * len(zone_roles)
    assert not per_zone.duplicated(["role", "zone"]).any()
    assert set(per_zone["zone"]) == set(model.zone_names)
    loop_roles = [r.name for r in ROLES if r.scope == "loop"]
    assert len(rows[rows["role"].isin(loop_roles)]) == len(model.air_loops) * len(loop_roles)
    core = rows[(rows["zone"] == "Core_mid") & (rows["role"] == "zone_temp")]
    assert core["point"].iloc[0].endswith("/Core_mid/ZN-T") and core["unit"].iloc[0] != ""
