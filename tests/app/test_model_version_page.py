"""A model of EnergyPlus 9.x in the app: uploaded on the Building page, or held by the session as a path, it is
refused with the clear message of :mod:`bsel.sim.versions` (its version, the engine's, the way to transition it),
never a traceback, and the session keeps the building it had."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from streamlit.testing.v1 import AppTest

from bsel.app.state import K_PAGE_ERROR, BuildingChoice
from bsel.buildings import get_building
from bsel.sim.model import read_epjson
from bsel.sim.versions import engine_version

ROOT = Path(__file__).resolve().parents[2]
APP = str(ROOT / "app.py")
ENGINE = "{}.{}".format(*engine_version())


def _idf_93() -> bytes:
    text = get_building("B_Denver").model_path.read_text()
    old, n = re.subn(r"^(\s*Version\s*,\s*)[0-9.]+;", r"\g<1>9.3;", text, count=1, flags=re.MULTILINE)
    assert n == 1
    return old.encode()


def _epjson_94() -> bytes:
    _, data = read_epjson(get_building("B_Denver").model_path)
    data["Version"] = {"Version 1": {"version_identifier": "9.4"}}
    return json.dumps(data).encode()


def _all_text(at: AppTest) -> str:
    parts = [e.value for e in at.error] + [m.value for m in at.markdown] + [c.value for c in at.caption]
    return "\n".join(str(p) for p in parts)


def _refused_cleanly(at: AppTest, name: str, version: str) -> None:
    assert not at.exception, [e.value for e in at.exception]
    assert at.session_state.get(K_PAGE_ERROR) is None  # no page failed behind page_guard either
    errors = [e.value for e in at.error if name in e.value]
    assert len(errors) == 1, [e.value for e in at.error]  # (a page may also say that what rests on it is missing)
    message = errors[0]
    assert f"{name}: the model is for EnergyPlus {version}, older than the engine bsel runs ({ENGINE})" in message
    assert "transition it to" in message and "IDFVersionUpdater" in message
    assert "unexpected" not in message  # a bsel error the app anticipates, not an internal one
    assert "Traceback" not in _all_text(at) and 'File "' not in _all_text(at)


@pytest.mark.parametrize(
    ("name", "data", "version"), [("office93.idf", _idf_93, "9.3"), ("office94.epJSON", _epjson_94, "9.4")]
)
def test_uploading_a_9x_model_shows_the_version_and_the_transition_path(app_env, name, data, version):
    spec = get_building("B_Denver")
    at = AppTest.from_file(APP, default_timeout=240)
    at.switch_page("pages/building.py").run()
    at.radio(key="building_mode").set_value("Upload a model").run()
    at.file_uploader(key="model_upload").set_value((name, data(), "text/plain"))
    at.file_uploader(key="weather_upload").set_value(("site.epw", spec.weather_path.read_bytes(), "text/plain"))
    at.run()
    [b for b in at.button if b.label == "Use this building"][0].click().run()
    _refused_cleanly(at, name, version)
    assert at.error[0].value.startswith("The uploaded building cannot be used: ")
    assert at.session_state["bsel_building"].ident == "B_Denver"  # the building in use is unchanged


def test_a_9x_model_held_by_path_is_refused_on_every_page_that_needs_it(app_env, tmp_path):
    spec = get_building("B_Denver")
    model = tmp_path / "office93.idf"
    model.write_bytes(_idf_93())
    at = AppTest.from_file(APP, default_timeout=240)
    at.session_state["bsel_building"] = BuildingChoice("custom", str(model), str(spec.weather_path), 0.0)
    for page in ("pages/building.py", "pages/selection.py"):
        at.switch_page(page).run()
        _refused_cleanly(at, "office93.idf", "9.3")
