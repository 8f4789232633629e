"""The reasons of the training settings are data (policy_library/training_settings.json), read by
``bsel library report``; a malformed file is reported with its name and the field."""

from __future__ import annotations

import json

import pytest

from bsel.policies.library import LibraryError
from bsel.policies.report import SETTINGS_FILE, SETTINGS_FORMAT, setting_reasons, training_settings


def test_the_shipped_file_gives_a_reason_for_every_setting_shown():
    reasons = setting_reasons()
    data = json.loads(SETTINGS_FILE.read_text(encoding="utf-8"))
    assert data["format"] == SETTINGS_FORMAT and "bsel library report" in data["read_by"]
    assert list(reasons) == list(data["reasons"]) and "learning_rate" in reasons and "gamma, gae_lambda" in reasons
    table = training_settings({"runs": {"r": {"config": {"ppo": {"learning_rate": 0.001}}}}}, reasons=reasons)
    assert list(table["setting"]) == list(reasons)
    assert table.set_index("setting").loc["learning_rate", "values"] == "0.001"


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("not json", "not a readable training-settings file"),
        (json.dumps({"format": "other/1", "reasons": {"a": "b"}}), "field 'format' must be"),
        (json.dumps({"format": SETTINGS_FORMAT}), "field 'reasons' must map"),
        (json.dumps({"format": SETTINGS_FORMAT, "reasons": {"a": 1}}), "field 'reasons' must map"),
    ],
)
def test_a_malformed_file_names_itself_and_the_field(tmp_path, content, match):
    path = tmp_path / "settings.json"
    path.write_text(content, encoding="utf-8")
    with pytest.raises(LibraryError, match=match) as info:
        setting_reasons(path)
    assert str(path) in str(info.value)
