"""The main flow in a real browser: start ``streamlit run app.py``, upload a log, run a selection, see the
assignment table, save a screenshot.

Needs Debian's ``chromium`` (``scripts/setup.sh`` installs it); the test fails, not skips, without it. Set
``BSEL_SAVE_SCREENSHOT=1`` to also copy the screenshot to ``docs/screenshots/selection.png``, and
``BSEL_BROWSER_LIBRARY=<dir>`` to run on another library than the tiny seeded one (e.g. the shipped one).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pandas as pd
import pytest

from tests.app import ZONES, make_tiny_library

ROOT = Path(__file__).resolve().parents[2]
UPLOAD = ROOT / "sample_logs" / "B_Denver_jan_explore.csv"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
WAIT_MS = 150_000


def _chromium() -> str:
    path = shutil.which("chromium") or "/usr/bin/chromium"
    if not Path(path).exists():
        pytest.fail(
            "chromium is not installed (scripts/setup.sh installs Debian's chromium); the browser test needs it"
        )
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    root = tmp_path_factory.mktemp("browser")
    library = Path(os.environ.get("BSEL_BROWSER_LIBRARY") or make_tiny_library(root / "library"))
    port = _free_port()
    env = {
        **os.environ,
        "BSEL_LIBRARY_DIR": str(library),
        "BSEL_STORE": str(root / "results" / "bsel.duckdb"),
        "BSEL_APP_TMP": str(root / "tmp"),
    }
    log = open(root / "streamlit.log", "wb")  # noqa: SIM115 - closed in the teardown
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "streamlit",
            "run",
            str(ROOT / "app.py"),
            "--server.headless",
            "true",
            "--server.port",
            str(port),
            "--server.address",
            "127.0.0.1",
            "--browser.gatherUsageStats",
            "false",
            "--server.fileWatcherType",
            "none",
        ],
        cwd=ROOT,
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    url = f"http://127.0.0.1:{port}"
    deadline = time.time() + 60
    while True:
        try:
            with urllib.request.urlopen(f"{url}/_stcore/health", timeout=2) as r:
                if r.status == 200:
                    break
        except OSError:
            pass
        if proc.poll() is not None or time.time() > deadline:
            proc.kill()
            log.close()
            pytest.fail(f"streamlit did not start: {(root / 'streamlit.log').read_text()[-2000:]}")
        time.sleep(0.3)
    try:
        yield url, library, root
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


@pytest.mark.browser
def test_upload_select_and_see_the_assignment(server, tmp_path):
    from playwright.sync_api import sync_playwright

    url, library, root = server
    policy_ids = set(pd.read_csv(library / "manifest.csv")["policy_id"])
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=_chromium(), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1100})
            page.set_default_timeout(WAIT_MS)
            page.goto(f"{url}/logs")
            page.get_by_role("heading", name="Logs").first.wait_for()

            page.locator('[data-testid="stFileUploaderDropzoneInput"]').set_input_files(str(UPLOAD))
            page.locator(f'[data-testid="stFileChipName"][title="{UPLOAD.name}"]').first.wait_for()
            page.get_by_role("button", name="Use these logs").click()
            page.get_by_text("Using 1 uploaded file(s)").wait_for()
            page.locator('[data-testid="stSidebarUserContent"]').get_by_text(UPLOAD.name).wait_for()

            page.locator('[data-testid="stSidebarNav"] a', has_text="Selection").click()
            # set the options and run the selection as soon as the form is there (this interrupts the run
            # with the default options, as a user changing the form would)
            seed = page.get_by_label("Seed")
            seed.fill("3")
            page.get_by_role("button", name="Run selection").click()
            page.get_by_text("seed 3,").wait_for()
            page.get_by_text(f"Assignment: {len(ZONES)} zones").wait_for()

            # the grid draws on a canvas; its accessible (hidden) table holds the cell texts
            cells = page.locator('[data-testid="stDataFrame"]').first.locator('[role="gridcell"]')
            cells.filter(has_text=ZONES[0]).first.wait_for(state="attached")
            texts = {t.strip() for t in cells.all_text_contents()}
            assert set(ZONES) <= texts, f"zones missing from the assignment table: {set(ZONES) - texts}"
            assert texts & policy_ids, "no policy id of the library in the assignment table"
            assert page.locator('[data-testid="stException"]').count() == 0
            assert page.locator('[data-testid="stAlertContentError"]').count() == 0

            shot = tmp_path / "selection.png"
            page.screenshot(path=str(shot), full_page=True)
            assert shot.stat().st_size > 10_000
            if os.environ.get("BSEL_SAVE_SCREENSHOT") == "1":
                target = ROOT / "docs" / "screenshots" / "selection.png"
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(shot, target)
        finally:
            browser.close()
