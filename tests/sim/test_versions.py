"""Models of another EnergyPlus version are refused with the file, both versions and the transition path."""

from __future__ import annotations

import json

import pytest

from bsel.buildings import get_building
from bsel.sim.model import ModelError, load_model, read_epjson
from bsel.sim.versions import engine_version, model_version


def test_engine_version_is_the_bundled_models():
    spec = get_building("B_SF")
    assert model_version(spec.model_path) == engine_version()


def test_idf_of_9_3_is_refused(tmp_path):
    text = get_building("B_SF").model_path.read_text()
    old = tmp_path / "office93.idf"
    old.write_text(text.replace("Version,25.2;", "Version,9.3;", 1))
    e = "{}.{}".format(*engine_version())
    with pytest.raises(
        ModelError,
        match=rf"office93\.idf: the model is for EnergyPlus 9\.3, older than the engine bsel runs \({e}\).*IDFVersionUpdater.*Transition-V9-3-0-to-V",  # noqa: E501
    ):
        load_model(old)


def test_epjson_loads_and_old_epjson_is_refused(tmp_path):
    _, data = read_epjson(get_building("B_SF").model_path)
    good = tmp_path / "office.epJSON"
    good.write_text(json.dumps(data))
    assert load_model(good).zone_names == get_building("B_SF").load().zone_names
    data["Version"] = {"Version 1": {"version_identifier": "9.3"}}
    old = tmp_path / "office93.epJSON"
    old.write_text(json.dumps(data))
    with pytest.raises(ModelError, match=r"office93\.epJSON: the model is for EnergyPlus 9\.3, older"):
        load_model(old)
