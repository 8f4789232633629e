"""Logs without the building's meters in the app: the Selection page picks every zone without an OPE score and
says, zone by zone, that its pick rests on the model alone (the job of ``bsel select``), without an error."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from streamlit.testing.v1 import AppTest

from bsel.app.state import K_PAGE_ERROR

ROOT = Path(__file__).resolve().parents[2]
APP = str(ROOT / "app.py")
SAMPLE = ROOT / "sample_logs" / "B_Denver_jan.csv"


def _unmetered_csv(zones: tuple[str, ...], days: int = 3) -> bytes:
    frame = pd.read_csv(SAMPLE)
    keep = frame["zone"].isin(zones) & (
        pd.to_datetime(frame["timestamp"]) < pd.Timestamp("2017-01-01") + pd.Timedelta(days=days)
    )
    meters = [c for c in frame.columns if c.startswith("zone_") and c.endswith("_kwh")]
    return frame[keep].drop(columns=meters).to_csv(index=False).encode()


@pytest.mark.slow
def test_selection_page_names_the_zones_that_rest_on_the_model_alone(app_env):
    at = AppTest.from_file(APP, default_timeout=240)
    at.switch_page("pages/logs.py").run()
    at.file_uploader(key="log_upload").set_value(("unmetered.csv", _unmetered_csv(("Core_mid",)), "text/csv")).run()
    at.button[0].click().run()
    at.switch_page("pages/selection.py").run()
    assert not at.exception, [e.value for e in at.exception]
    assert at.session_state.get(K_PAGE_ERROR) is None
    assert not at.error, [e.value for e in at.error]
    table = at.dataframe[0].value
    assert table["zone"].tolist() == ["Core_mid"]
    assert table["evidence"].tolist() == ["weak"]
    why = table["why the evidence is weak"].iloc[0]
    assert "no meter-based credit under site" in why and "rests on the model alone" in why
