"""The app in a real browser: start ``streamlit run app.py``, then (1) upload a log, run a selection, see the
assignment table; (2) walk every page on the sample data, switch to B_SF, upload two zones of its logs, try to
export the unvalidated pick, run a one-day validation in EnergyPlus (refinement, guard and fixed-fraction
reference on) and check what an engineer reads: no traceback, no "nan", no file names, equation numbers or server
paths in the page text, no term of the method without its plain words and no policy id without its plain label;
the Validation page's counts and energy figures (default, pick, what ships) equal the store's, its charts show
what ships beside the pick and the default and add up to the KPI table's total; the Export page's table and
message, the zip it hands out and the zip's ``manifest.json`` and ``selection.json`` say what the Validation page
said. A screenshot of every page is saved.

Needs Debian's ``chromium`` (``scripts/setup.sh`` installs it); the test fails, not skips, without it. Set
``BSEL_SAVE_SCREENSHOT=1`` to also copy the screenshots to ``docs/screenshots/<page>.png``, and
``BSEL_BROWSER_LIBRARY=<dir>`` to run on another library than the tiny seeded one (e.g. the shipped one).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import pandas as pd
import pytest

from bsel.bench.app import free_port, start_server, wait_until_healthy
from tests.app import TINY_LIBRARY, ZONES
from tests.factories import make_library

ROOT = Path(__file__).resolve().parents[2]
UPLOAD = ROOT / "sample_logs" / "B_Denver_jan_explore.csv"
SF_LOGS = ROOT / "sample_logs" / "B_SF_jan.csv"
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


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    root = tmp_path_factory.mktemp("browser")
    library = Path(os.environ.get("BSEL_BROWSER_LIBRARY") or make_library(root / "library", **TINY_LIBRARY).directory)
    port = free_port()
    env = {
        **os.environ,
        "BSEL_LIBRARY_DIR": str(library),
        "BSEL_STORE": str(root / "results" / "bsel.duckdb"),
        "BSEL_APP_TMP": str(root / "tmp"),
    }
    log = open(root / "streamlit.log", "wb")  # noqa: SIM115 - closed in the teardown
    proc = start_server(port, env, stdout=log)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_until_healthy(url, proc, timeout_s=60)
    except RuntimeError:
        proc.kill()
        log.close()
        pytest.fail(f"streamlit did not start: {(root / 'streamlit.log').read_text()[-2000:]}")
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
@pytest.mark.slow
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

            page.locator('[data-testid="stFileUploaderDropzoneInput"]').first.set_input_files(str(UPLOAD))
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

            _screenshot(page, tmp_path, "selection")
        finally:
            browser.close()


# ---------------------------------------------------------------------------------------------- every page

#: What must never be in the text of a page: an engineer reads numbers, units and plain words.
FORBIDDEN = {
    "nan": re.compile(r"(?<![\w-])[+-]?nan(?![\w-])", re.IGNORECASE),
    "a documentation or code file": re.compile(r"\b[\w/-]+\.(?:md|py|idf|epjson|duckdb)\b", re.IGNORECASE),
    "an equation or section number": re.compile(
        r"\b(?:Algorithm|Equation|Eq\.|Section|method\.md)\s*\d|\b\d\.\d\s*/\s*\d\.\d\b|\breward\s+\d\.\d",
        re.IGNORECASE,
    ),
    "a server path": re.compile(r"(?:^|[\s(\"'])/(?:tmp|work|home|usr|var|root|opt)/"),
    "a command line": re.compile(r"\bbsel (?:ground-truth|rank|select|validate|library)\b|\bpython -m\b"),
    "a raw key": re.compile(r"\b(?:total_kwh|discomfort_kh|hours_outside_1k|policy_index|selected: (?:True|False))\b"),
}


def _page_text(page) -> str:
    """Everything an engineer can read: the page's text, the cells of every table (drawn on a canvas; their
    accessible copy holds the texts), and the titles, axis labels and text of every chart."""
    body = page.locator("body").inner_text()
    cells = page.locator(
        '[data-testid="stDataFrame"] [role="gridcell"], [data-testid="stDataFrame"] [role="columnheader"]'
    )
    charts = page.evaluate(
        """() => Array.from(document.querySelectorAll('.js-plotly-plot')).map(el => [
            el.layout && el.layout.title ? (el.layout.title.text || '') : '',
            ...Object.keys(el.layout || {}).filter(k => /^[xy]axis\\d*$/.test(k))
                .map(k => (el.layout[k].title && el.layout[k].title.text) || ''),
            ...((el.data || []).map(t => (t.name || '') + ' '
                + (Array.isArray(t.text) ? t.text.join(' ') : (t.text || '')))),
        ].join(' | '))"""
    )
    return "\n".join([body, *cells.all_text_contents(), *charts])


def _check_page(page, where: str, labels: dict[str, str] | None = None) -> str:
    """No traceback, nothing of :data:`FORBIDDEN`, no term of :data:`bsel.app.labels.JARGON` without its plain
    words and, with ``labels`` (policy id -> its plain label), no policy id without its label on the page;
    returns its text."""
    from bsel.app.labels import unlabelled_jargon

    assert page.locator('[data-testid="stException"]').count() == 0, f"{where}: a traceback is shown"
    errors = page.locator('[data-testid="stAlertContentError"]').all_inner_texts()
    assert not errors, f"{where}: errors shown: {errors}"
    text = _page_text(page)
    for what, pattern in FORBIDDEN.items():
        found = sorted({m.group(0).strip() for m in pattern.finditer(text)})
        assert not found, f"{where}: the page shows {what}: {found}"
    jargon = unlabelled_jargon(text)
    assert not jargon, f"{where}: the page shows {jargon} without saying in plain words what they are"
    if labels:
        bare = sorted(pid for pid in _policy_ids(text, labels) if labels[pid] not in text)
        assert not bare, f"{where}: policy ids shown without their plain label: {bare[:5]}"
    return text


def _policy_ids(text: str, labels: dict[str, str]) -> set[str]:
    """The policy ids of ``labels`` that ``text`` shows (whole ids: ``r0/1`` is not ``r0/10``)."""
    ids = sorted(labels, key=len, reverse=True)
    pattern = re.compile(r"(?<![\w/:.-])(?:" + "|".join(re.escape(i) for i in ids) + r")(?![\w/.-])")
    return {m.group(0) for m in pattern.finditer(text)}


def _settle(page, timeout_s: float = 150) -> None:
    """Wait until the script run is over (Streamlit's status widget gone) and the page has drawn."""
    deadline = time.time() + timeout_s
    time.sleep(0.5)
    while time.time() < deadline:
        if page.locator('[data-testid="stStatusWidget"]').count() == 0:
            break
        time.sleep(0.25)
    time.sleep(0.7)


def _screenshot(page, folder: Path, name: str) -> None:
    """A screenshot of the whole page, under 400 kB (palette PNG), copied to ``docs/screenshots/`` when
    ``BSEL_SAVE_SCREENSHOT=1``."""
    from PIL import Image

    shot = folder / f"{name}.png"
    # Streamlit scrolls inside its main panel, not the document: grow the window to the panel's height first
    height = page.evaluate(
        """() => { const el = document.querySelector('[data-testid="stMain"]')
                              || document.querySelector('section.main');
                   return el ? el.scrollHeight : document.body.scrollHeight; }"""
    )
    viewport = page.viewport_size
    page.set_viewport_size({"width": viewport["width"], "height": int(min(max(height, viewport["height"]), 5000))})
    time.sleep(1.0)  # charts redraw at the new size
    page.screenshot(path=str(shot), full_page=True)
    page.set_viewport_size(viewport)
    Image.open(shot).convert("RGB").quantize(colors=128).save(shot, optimize=True)
    size = shot.stat().st_size
    assert 10_000 < size < 400_000, f"{name}: screenshot of {size} bytes"
    if os.environ.get("BSEL_SAVE_SCREENSHOT") == "1":
        target = ROOT / "docs" / "screenshots" / f"{name}.png"
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shot, target)


def _go(page, title: str) -> None:
    nav = page.locator('[data-testid="stSidebarNav"] a')
    nav.filter(has=page.get_by_text(title, exact=True)).first.click()
    page.get_by_role("heading", name=title).first.wait_for()


def _table_row(page, label: str) -> dict[str, str]:
    """Column name -> cell text of the table row whose first cell is ``label``."""
    for table in page.locator('[data-testid="stDataFrame"]').all():
        head = [h.strip() for h in table.locator('[role="columnheader"]').all_text_contents()]
        for row in table.locator('[role="row"]').all():
            cells = [c.strip() for c in row.locator('[role="gridcell"]').all_text_contents()]
            if cells and cells[0] == label:
                return dict(zip(head[-len(cells) :], cells, strict=True))
    raise AssertionError(f"no table row {label!r}")


def _chart(page, title_start: str) -> list[dict]:
    """The traces (name, x, y) of the chart whose title starts with ``title_start`` (as plotted: the decoded
    values of Plotly's full data)."""
    charts = page.evaluate(
        """() => Array.from(document.querySelectorAll('.js-plotly-plot')).map(el => ({
            title: el.layout && el.layout.title ? (el.layout.title.text || '') : '',
            traces: (el._fullData || el.data || []).map(t => ({
                name: t.name || '', x: Array.from(t.x || []), y: Array.from(t.y || []),
            })),
        }))"""
    )
    found = [c for c in charts if re.sub(r"<[^>]+>", "", c["title"]).startswith(title_start)]
    assert found, f"no chart titled {title_start!r}: {[c['title'] for c in charts]}"
    return found[0]["traces"]


#: Two zones of B_SF whose one-day validation from Tuesday 3 January refines the pick into constant fractions the
#: guard keeps (so that what ships differs from the pick and has a zip to download).
SF_ZONES = ("Perimeter_bot_ZN_2", "Perimeter_top_ZN_2")


def _two_zone_log(folder: Path) -> Path:
    """Three working days (Tuesday 3 January 2017 on) of :data:`SF_ZONES` of B_SF's sample log."""
    frame = pd.read_csv(SF_LOGS)
    t = pd.to_datetime(frame["timestamp"])
    keep = frame["zone"].isin(SF_ZONES) & (t >= "2017-01-03") & (t < "2017-01-06")
    path = folder / "B_SF_two_zones.csv"
    frame[keep].to_csv(path, index=False)
    return path


def _choose_building(page, key: str) -> None:
    """The Building page's bundled building ``key``, chosen as an engineer does (open the list, click it)."""
    _go(page, "Building")
    page.get_by_role("combobox", name="Bundled building").click()
    page.get_by_role("option", name=re.compile(rf"^{re.escape(key)}:")).click()
    page.get_by_role("heading", name=re.compile(rf"^{re.escape(key)}:")).first.wait_for()
    _settle(page)


def _rows(page, column: str) -> list[dict[str, str]]:
    """Every row (column name -> cell text) of the first table that has a column ``column``."""
    for table in page.locator('[data-testid="stDataFrame"]').all():
        head = [h.strip() for h in table.locator('[role="columnheader"]').all_text_contents()]
        if column not in head:
            continue
        out = []
        for row in table.locator('[role="row"]').all():
            cells = [c.strip() for c in row.locator('[role="gridcell"]').all_text_contents()]
            if cells:
                out.append(dict(zip(head[-len(cells) :], cells, strict=True)))
        return out
    raise AssertionError(f"no table with a column {column!r}")


def _kwh(text: str) -> float:
    return float(text.replace(",", ""))


#: The line the Validation page shows when the job ends: what the guard keeps, hands back and ships.
GUARDED_LINE = re.compile(
    r"Guarded assignment \((\d+) zone\(s\) keep a policy or a constant fraction, (\d+) handed back by the guard"
    r"(?:, (\d+) set to the building's own controller by the refinement)?, \d+ extra simulations\): (.+?)\. "
    r"This is what Export ships\."
)
#: The Export page's message on a validated selection.
EXPORT_LINE = re.compile(
    r"Validated (\d+) day\(s\) from ([\d-]+): (.+?)\. The zip holds (\d+) of the (\d+) zone\(s\) in the table"
    r"[^;.]*(?:; (\d+) go back to the building's own controller)?\."
)


def _stored_validation(root: Path, building: str) -> tuple[dict, dict[str, dict]]:
    """The report of the latest validation job of ``building`` (as the app keeps it) and the store's KPIs of its
    runs by what they stand for: ``default``, ``selected`` and ``guarded`` (the stored run of what ships: its own
    run when the guard ships an assignment of its own, else the default or selected run it equals)."""
    from bsel.app.jobs import list_jobs
    from bsel.store import ResultsStore

    reports = [j.result for j in list_jobs(root / "results" / "jobs", "validation") if j.state == "done"]
    report = next(r for r in reports if r["building"] == building)
    store = ResultsStore(root / "results" / "bsel.duckdb", lock_timeout=30)
    runs = store.list_runs(kind="validation", group_id=report["group_id"])
    runs = runs[runs["status"] == "done"]
    kpis = store.kpis(runs["run_id"].tolist()).set_index("controller")
    out = {c: kpis.loc[c].to_dict() for c in ("default", "selected")}
    held = {z: p for z, p in report["guarded"]["assignment"].items() if p is not None}
    picked = {z: p for z, p in report["assignment"].items() if p is not None}
    if not held:
        out["guarded"] = out["default"]
    elif held == picked:
        out["guarded"] = out["selected"]
    else:
        assert "guarded" in kpis.index, "the guard ships an assignment of its own, yet no run of it is stored"
        out["guarded"] = kpis.loc["guarded"].to_dict()
    return report, out


@pytest.mark.browser
@pytest.mark.slow
def test_every_page_validation_and_export(server, tmp_path):
    from playwright.sync_api import sync_playwright

    from bsel.app.labels import policy_labels
    from bsel.policies import PolicyLibrary

    url, library, root = server
    labels = policy_labels(PolicyLibrary.load(library).manifest)
    t0 = time.perf_counter()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=_chromium(), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.set_default_timeout(WAIT_MS)
            # the sample data of a fresh session: every page
            page.goto(url)
            page.get_by_text("Best policy per zone by each method").wait_for()
            page.locator('[data-testid="stDataFrame"]').nth(1).wait_for()  # every method's rankings, in the background
            _settle(page)
            text = _check_page(page, "overview", labels)
            assert "Selected policy per zone" in text
            _screenshot(page, tmp_path, "overview")
            for title, ready in (
                ("Building", "VAV zones"),
                ("Logs", "B_Denver_jan.csv"),
                ("Clusters", "Clusters and their representatives"),
                ("Rankings", "evidence for each method's best policy"),
                ("Selection", f"Assignment: {len(ZONES)} zones"),
            ):
                _go(page, title)
                page.get_by_text(ready).first.wait_for()
                _settle(page)
                text = _check_page(page, title, labels)
                _screenshot(page, tmp_path, title.lower())
            # B_SF with two zones of its sample logs (uploaded) for the export and the one-day validation
            _choose_building(page, "B_SF")
            _go(page, "Logs")
            page.locator('[data-testid="stFileUploaderDropzoneInput"]').first.set_input_files(
                str(_two_zone_log(tmp_path))
            )
            page.get_by_role("button", name="Use these logs").click()
            page.get_by_text("Using 1 uploaded file(s)").wait_for()
            _settle(page)
            _check_page(page, "logs after the upload", labels)
            _screenshot(page, tmp_path, "logs")

            _go(page, "Export")
            page.get_by_text("has not been validated").wait_for()
            _settle(page)
            _check_page(page, "export before validation", labels)
            assert page.get_by_role("button", name="Build the zip").count() == 0, "an unchecked pick is handed out"
            page.get_by_text("Export without validation").click()
            page.get_by_role("button", name="Build the zip").wait_for()

            _go(page, "Validation")
            page.get_by_role("button", name="Launch the validation").wait_for()
            _settle(page)
            _check_page(page, "validation form", labels)
            days = page.get_by_label("Days")
            days.fill("1")
            days.press("Tab")
            budget = page.get_by_label("Most simulations")
            budget.fill("20")
            budget.press("Tab")
            page.get_by_text("Reference: also simulate").click()
            page.get_by_role("button", name="Launch the validation").click()
            page.get_by_text("Validation running").first.wait_for()
            page.get_by_text("Validation finished").first.wait_for(timeout=400_000)
            page.get_by_text("Building HVAC energy per hour").first.wait_for()
            _settle(page)
            text = _check_page(page, "validation results", labels)
            assert "Guarded assignment" in text and "best fixed fraction" in text
            guarded_line = GUARDED_LINE.search(text)
            assert guarded_line, "the Validation page does not say what the guard keeps and hands back"
            kept, handed_back = int(guarded_line.group(1)), int(guarded_line.group(2))
            to_default, shipped_summary = int(guarded_line.group(3) or 0), guarded_line.group(4)

            # what the page says is what the store holds: the guard's counts are the report's, the energy of the
            # default, the pick and what ships is that of their stored runs (to the page's two decimals)
            report, stored = _stored_validation(root, "B_SF")
            assert kept == sum(p is not None for p in report["guarded"]["assignment"].values())
            assert handed_back == len(report["guarded"]["reverted"])
            total = _table_row(page, "HVAC energy, all carriers (kWh)")
            for controller in ("default", "selected", "guarded"):
                shown, kwh = _kwh(total[controller]), float(stored[controller]["total_kwh"])
                assert abs(shown - kwh) <= 0.005 + 1e-9 * kwh, f"{controller}: page {shown} kWh, store {kwh} kWh"

            # the charts show what ships beside the pick and the default, and the chart over time adds up to the
            # KPI table's total, controller by controller
            traces = {t["name"]: t for t in _chart(page, "Building HVAC energy per hour")}
            assert set(traces) == {"default", "selected", "guarded"}, set(traces)
            for controller in traces:
                table_kwh = _kwh(total[controller])
                chart_kwh = sum(traces[controller]["y"])
                assert len(traces[controller]["y"]) == 24, "a one-day run is charted per hour"
                assert chart_kwh == pytest.approx(table_kwh, rel=0.005), f"{controller}: chart {chart_kwh} vs table"
            zone_traces = {t["name"] for t in _chart(page, "Share of the building's HVAC energy per zone")}
            assert zone_traces == {"default", "selected", "guarded"}, zone_traces
            energy = {t["name"]: t for t in _chart(page, "HVAC energy: total and end uses")}
            for controller, trace in energy.items():
                values = dict(zip(trace["x"], trace["y"], strict=True))
                parts = sum(v for k, v in values.items() if k != "Total")
                assert parts == pytest.approx(values["Total"], rel=0.005), f"{controller}: end uses vs total"
            _screenshot(page, tmp_path, "validation")

            _go(page, "Fine-tune")
            page.get_by_text("Starting point: the guarded assignment of your latest validation").wait_for()
            _settle(page)
            nothing = "nothing to fine-tune from it" in _check_page(page, "fine-tune start", labels)
            library_kept = sum(
                p is not None and not p.startswith("fixed:") for p in report["guarded"]["assignment"].values()
            )
            assert nothing == (library_kept == 0), "the page offers to fine-tune what the guard did not keep"
            if nothing:  # no library policy kept: the page offers to start from the pick instead
                page.get_by_text("Fine-tune the selection as picked").click()
            page.get_by_role("button", name="Launch the fine-tuning").wait_for()
            _settle(page)
            text = _check_page(page, "fine-tune form", labels)
            assert "the guarded assignment of your latest validation" in text
            _screenshot(page, tmp_path, "finetune")

            _go(page, "Export")
            page.get_by_text("Validated 1 day(s)").wait_for()
            _settle(page)
            text = _check_page(page, "export after validation", labels)
            _screenshot(page, tmp_path, "export")
            _check_export(page, text, report, kept, handed_back, to_default, shipped_summary)
        finally:
            browser.close()
    print(f"every page, validation and export in the browser: {time.perf_counter() - t0:.0f} s")


def _check_export(page, text: str, report: dict, kept: int, handed_back: int, to_default: int, summary: str) -> None:
    """The Export page after the validation: its table, its message, the zip it hands out and the zip's
    ``manifest.json`` and ``selection.json`` tell what the Validation page told (``kept``, ``handed_back``,
    ``to_default`` and the verdict's ``summary`` it showed) and what the validation's ``report`` holds."""
    import json
    import zipfile

    from bsel.app.export_view import HANDED_BACK

    rows = _rows(page, "in the zip")
    zones = [r["zone"] for r in rows]
    in_zip = sorted(r["zone"] for r in rows if r["in the zip"] != HANDED_BACK)
    going_back = sorted(r["zone"] for r in rows if r["in the zip"] == HANDED_BACK)
    line = EXPORT_LINE.search(text)
    assert line, "the Export page does not say what the zip holds"
    assert (int(line.group(1)), line.group(2)) == (report["days"], report["start"])
    assert line.group(3) == summary, "Export and Validation state different verdicts of what ships"
    assert int(line.group(4)) == kept == len(in_zip) and int(line.group(5)) == len(rows)
    assert int(line.group(6) or 0) == handed_back + to_default == len(going_back)
    if not kept:
        page.get_by_text("Nothing to export").wait_for()
        return
    page.get_by_role("button", name="Build the zip").click()
    download = page.get_by_role("button", name=re.compile(r"^Download the policies zip"))
    download.wait_for()
    with page.expect_download() as event:
        download.click()
    with zipfile.ZipFile(event.value.path()) as z:
        manifest = json.loads(z.read("manifest.json"))
        selection = json.loads(z.read("selection.json"))
        onnx = sorted(n for n in z.namelist() if n.endswith(".onnx"))
    assert len(onnx) == kept == len(manifest["zones"]), (onnx, sorted(manifest["zones"]))
    assert sorted(manifest["zones"]) == in_zip
    assert sorted(manifest["zones"][z]["file"] for z in in_zip) == onnx
    validation = manifest["validation"]
    assert validation["group_id"] == report["group_id"] and validation["guarded"] is True
    assert len(validation["reverted"]) == handed_back and set(validation["reverted"]) <= set(going_back)
    assert sorted(validation["default_controller_zones"]) == going_back
    by_zone = {r["zone"]: r for r in rows}
    for zone, entry in manifest["zones"].items():
        assert entry["policy_id"] == by_zone[zone]["policy id"] == report["guarded"]["assignment"][zone]
    picks = {z: s["policy_id"] for z, s in selection["zones"].items()}  # the pick the validation checked
    assert sorted(picks) == sorted(zones) and picks == {z: p for z, p in report["assignment"].items() if p}
