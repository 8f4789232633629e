"""The app's Ray setting: ``BSEL_RAY_ADDRESS`` (else ``RAY_ADDRESS``) reaches every job worker as ``RAY_ADDRESS``,
which each simulation stage reads (:func:`bsel.parallel.ray_init`), and the sidebar says where simulations run."""

from __future__ import annotations

import os
import time
from pathlib import Path

from bsel.app.jobs import read_job, start_job
from bsel.app.settings import AppSettings


def _report_ray_address(params, progress):  # run by the worker process
    progress("default", 1, 1)
    return {"ray_address": os.environ.get("RAY_ADDRESS")}


def _run(tmp_path) -> dict:
    job = start_job(tmp_path, "tests.app.test_ray_setting:_report_ray_address", {})
    deadline = time.time() + 60
    while time.time() < deadline and not read_job(tmp_path, job).finished:
        time.sleep(0.1)
    status = read_job(tmp_path, job)
    assert status.state == "done", status.error
    return status.result


def test_the_cluster_address_reaches_the_job_workers(tmp_path, monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.delenv("BSEL_RAY_ADDRESS", raising=False)
    assert AppSettings.from_env().ray_address is None
    assert _run(tmp_path / "local") == {"ray_address": None}
    monkeypatch.setenv("BSEL_RAY_ADDRESS", " 10.0.0.5:6379 ")
    assert AppSettings.from_env().ray_address == "10.0.0.5:6379"
    assert _run(tmp_path / "cluster") == {"ray_address": "10.0.0.5:6379"}
    monkeypatch.delenv("BSEL_RAY_ADDRESS")
    monkeypatch.setenv("RAY_ADDRESS", "10.0.0.6:6379")
    assert AppSettings.from_env().ray_address == "10.0.0.6:6379"


def test_the_sidebar_says_where_simulations_run(app_env, monkeypatch):
    from streamlit.testing.v1 import AppTest

    monkeypatch.setenv("BSEL_RAY_ADDRESS", "10.0.0.5:6379")
    at = AppTest.from_file(str(Path(__file__).resolve().parents[2] / "app.py"), default_timeout=120)
    at.switch_page("pages/logs.py").run()  # not the Overview page: its ranking thread outlives the test
    assert not at.exception
    assert any("Ray cluster at" in m.value and "10.0.0.5:6379" in m.value for m in at.sidebar.markdown)
