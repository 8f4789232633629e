"""App responsiveness: a fresh server to the first full page in a real browser, a page switch, and (AppTest) a
fresh session to the Rankings page showing the default result.

**Browser** (Playwright driving Debian's ``chromium`` headless): ``browser_cold_s`` is the time from starting a
fresh ``streamlit run app.py`` process (empty caches, in memory and on disk) to the Overview page usable in a new
browser tab (drawn with its inputs, the default selection and then every method's rankings computed in the
background with a progress bar; every page can be opened meanwhile); ``browser_selection_s`` to the selection's
assignment table shown; ``browser_complete_s`` to the Overview's full result (every method's best policy per zone
too); ``browser_switch_s`` the median time
from a click on another page in the sidebar (Rankings, Selection, Clusters, then Overview again) to that page
showing its result; ``browser_session_s`` a second browser tab on the warm server to the full Overview. Targets:
cold < 10 s, switch < 2 s. Without chromium or Playwright the browser figures are ``null`` with the reason in
``browser_error``.

**AppTest**: measured with Streamlit's ``AppTest`` (the app's scripts run in-process, as a server would run them,
without a browser): ``cold`` is the first session of a fresh Python process (empty caches: library, building model,
logs, every (zone, method) ranking), ``warm`` a second session in the same process (caches filled, as for the second
user of a running server). Both open ``pages/rankings.py`` on the defaults (B_Denver, ``sample_logs/
B_Denver_jan.csv``, the library of ``BSEL_LIBRARY_DIR`` or the app's default set ``site``) and check that the
side-by-side ranking table is there and that no error was shown. The cold session runs in a subprocess so that it
is cold whatever imported this module; the import of Streamlit and bsel is reported separately (``import_s``).

Prints the figures, then, last, one JSON line ``{"browser_cold_s": .., "browser_switch_s": .., "cold_s": ..,
"warm_s": .., ...}`` (AppTest target warm < 5 s).

    python -m bsel.bench.app [--library DIR] [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from bsel.bench import checkout_root

ROOT = checkout_root()
TIMEOUT_S = 1800
#: Page (sidebar title) -> a text the page shows once its result is there.
_READY = {
    "Overview": "Best policy per zone by each method",
    "Rankings": "evidence for each method's best policy",
    "Selection": "Assignment:",
    "Clusters": "Clusters and their representatives",
}
_CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking"]


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(port: int, env: dict[str, str], stdout=subprocess.DEVNULL) -> subprocess.Popen:
    """``streamlit run app.py`` of this checkout, headless on 127.0.0.1:``port``, without file watching."""
    return subprocess.Popen(
        [sys.executable, "-m", "streamlit", "run", str(ROOT / "app.py"), "--server.headless", "true",
         "--server.port", str(port), "--server.address", "127.0.0.1", "--browser.gatherUsageStats",
         "false", "--server.fileWatcherType", "none"],
        cwd=ROOT,
        env=env,
        stdout=stdout,
        stderr=subprocess.STDOUT,
    )  # fmt: skip


def wait_until_healthy(url: str, proc: subprocess.Popen, timeout_s: float = 120.0) -> None:
    """Poll ``<url>/_stcore/health`` until it answers 200; ``RuntimeError`` if the server exits or times out."""
    import urllib.request

    deadline = time.perf_counter() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(f"{url}/_stcore/health", timeout=1) as r:
                if r.status == 200:
                    return
        except OSError:
            if proc.poll() is not None or time.perf_counter() > deadline:
                raise RuntimeError("the streamlit server did not start") from None
            time.sleep(0.05)


def _idle(page, timeout_s: float = 300.0) -> None:
    """Until Streamlit's script run is over (its status widget gone)."""
    deadline = time.perf_counter() + timeout_s
    while time.perf_counter() < deadline and page.locator('[data-testid="stStatusWidget"]').count():
        time.sleep(0.05)


def browser_timings(env: dict[str, str], switches: int = 2) -> dict:
    """Cold start of a fresh server to the full Overview, page switches and a second session (seconds)."""
    import shutil
    import tempfile

    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    if not Path(chromium).exists():
        raise FileNotFoundError("chromium is not installed")
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory(prefix="bsel-bench-app-") as tmp:
        server_env = {**env, "BSEL_APP_TMP": tmp}
        server_env.setdefault("BSEL_STORE", str(Path(tmp) / "bsel.duckdb"))
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=_CHROMIUM_ARGS)
            t0 = time.perf_counter()
            proc = start_server(port, server_env)
            try:
                wait_until_healthy(url, proc)
                server_s = time.perf_counter() - t0
                page = browser.new_page(viewport={"width": 1400, "height": 1000})
                page.set_default_timeout(TIMEOUT_S * 1000)
                page.goto(url)
                # usable: the page drawn with its inputs, the heavy work announced with its progress bar
                page.get_by_text("Policy library").first.wait_for()
                page.get_by_text("in the background").or_(page.get_by_text("Selected policy per zone")).first.wait_for()
                cold_s = time.perf_counter() - t0
                page.get_by_text("Selected policy per zone").first.wait_for()
                page.locator('[data-testid="stDataFrame"]').first.wait_for()
                selection_s = time.perf_counter() - t0
                page.get_by_text(_READY["Overview"]).first.wait_for()
                page.locator('[data-testid="stDataFrame"]').nth(1).wait_for()
                _idle(page)
                first_s = time.perf_counter() - t0
                if page.locator('[data-testid="stException"], [data-testid="stAlertContentError"]').count():
                    raise RuntimeError("the Overview page shows an error")
                switch = []
                for _ in range(switches):
                    for title in ("Rankings", "Selection", "Clusters", "Overview"):
                        t = time.perf_counter()
                        page.locator('[data-testid="stSidebarNav"] a', has_text=title).first.click()
                        page.get_by_role("heading", name=title if title != "Overview" else "bsel").first.wait_for()
                        page.get_by_text(_READY[title]).first.wait_for()
                        _idle(page)
                        switch.append(time.perf_counter() - t)
                t = time.perf_counter()
                second = browser.new_page(viewport={"width": 1400, "height": 1000})
                second.set_default_timeout(TIMEOUT_S * 1000)
                second.goto(url)
                second.get_by_text(_READY["Overview"]).first.wait_for()
                _idle(second)
                session_s = time.perf_counter() - t
            finally:
                proc.terminate()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                browser.close()
    switch.sort()
    return {
        "browser_cold_s": round(cold_s, 2),
        "browser_selection_s": round(selection_s, 2),
        "browser_complete_s": round(first_s, 2),
        "browser_server_up_s": round(server_s, 2),
        "browser_switch_s": round(switch[len(switch) // 2], 2),
        "browser_switch_max_s": round(switch[-1], 2),
        "browser_switch_all_s": [round(x, 2) for x in switch],
        "browser_session_s": round(session_s, 2),
    }


def _session(tag: str) -> dict:
    """One fresh AppTest session opening the Rankings page; seconds until it has rendered."""
    from streamlit.testing.v1 import AppTest

    at = AppTest.from_file(str(ROOT / "app.py"), default_timeout=TIMEOUT_S)
    t0 = time.perf_counter()
    at.switch_page("pages/rankings.py").run()
    wall = time.perf_counter() - t0
    if at.exception or at.error:
        raise RuntimeError(
            f"{tag}: the Rankings page failed: {[e.value for e in at.exception] + [e.value for e in at.error]}"
        )
    if not at.dataframe or not any("rank" in str(c) for c in at.dataframe[0].value.columns):
        raise RuntimeError(f"{tag}: the Rankings page shows no ranking table")
    table = at.dataframe[0].value
    return {"wall_s": wall, "n_policies": len(table)}


def _cold_child() -> None:
    """Run in the subprocess: import, then one cold session; print one JSON line."""
    t0 = time.perf_counter()
    import streamlit  # noqa: F401

    import bsel.app.engine  # noqa: F401
    import bsel.selection  # noqa: F401

    import_s = time.perf_counter() - t0
    out = _session("cold")
    out["import_s"] = import_s
    warm = [_session(f"warm {i}")["wall_s"] for i in range(int(os.environ.get("BSEL_BENCH_REPEATS", "2")))]
    out["warm_s"] = warm
    print(json.dumps(out))


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--library", default=None, help="policy library folder (default: BSEL_LIBRARY_DIR, else the site set)"
    )
    parser.add_argument("--repeats", type=int, default=2, help="warm sessions; the median is reported")
    parser.add_argument("--no-browser", action="store_true", help="AppTest figures only")
    args = parser.parse_args(argv)
    env = {**os.environ, "BSEL_BENCH_REPEATS": str(args.repeats)}
    if args.library:
        env["BSEL_LIBRARY_DIR"] = str(Path(args.library).resolve())
    browser: dict = {"browser_cold_s": None, "browser_switch_s": None}
    if not args.no_browser:
        try:
            browser.update(browser_timings(env))
        except Exception as exc:  # noqa: BLE001 - reported, the AppTest figures still count
            browser["browser_error"] = f"{type(exc).__name__}: {exc}"
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", "from bsel.bench.app import _cold_child; _cold_child()"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    process_s = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"benchmark session failed:\n{proc.stderr[-3000:]}")
    child = json.loads(proc.stdout.strip().splitlines()[-1])
    warm = sorted(child["warm_s"])
    from bsel.policies.sets import LIBRARY_SETS, default_set

    library = env.get("BSEL_LIBRARY_DIR") or str(LIBRARY_SETS[default_set("site")])
    result = {
        **browser,
        "target_browser_cold_s": 10.0,
        "target_browser_switch_s": 2.0,
        "cold_s": round(child["wall_s"], 2),
        "warm_s": round(warm[len(warm) // 2], 2),
        "warm_all_s": [round(w, 2) for w in child["warm_s"]],
        "import_s": round(child["import_s"], 2),
        "cold_process_s": round(process_s, 2),
        "n_policies": child["n_policies"],
        "building": "B_Denver",
        "logs": "sample_logs/B_Denver_jan.csv",
        "library": str(Path(library).relative_to(ROOT)) if Path(library).is_relative_to(ROOT) else Path(library).name,
        "harness": "chromium + fresh streamlit server; streamlit AppTest (in-process, no browser)",
        "target_warm_s": 5.0,
    }
    if result.get("browser_cold_s") is not None:
        print(
            f"browser: fresh server to the Overview usable {result['browser_cold_s']:.1f} s (server up "
            f"{result['browser_server_up_s']:.1f} s; selection shown {result['browser_selection_s']:.1f} s; every "
            f"method's rankings {result['browser_complete_s']:.1f} s, both computed in the background); page "
            f"switch {result['browser_switch_s']:.2f} s (max {result['browser_switch_max_s']:.2f} s); a new tab on "
            f"the warm server {result['browser_session_s']:.1f} s"
        )
    else:
        print(f"browser: not measured ({result.get('browser_error', 'skipped')})")
    print(f"cold session to Rankings: {result['cold_s']:.1f} s (+ {result['import_s']:.1f} s imports)")
    print(f"warm session to Rankings: {result['warm_s']:.2f} s (runs: {result['warm_all_s']})")
    print(f"{result['n_policies']} policies, 15 zones, 5 methods; {result['harness']}")
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
