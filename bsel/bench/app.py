"""App responsiveness: time from a fresh session to the Rankings page showing the default result.

Measured with Streamlit's ``AppTest`` (the app's scripts run in-process, as a server would run them, without a
browser): ``cold`` is the first session of a fresh Python process (empty caches: library, building model, logs,
every (zone, method) ranking), ``warm`` a second session in the same process (caches filled, as for the second
user of a running server). Both open ``pages/rankings.py`` on the defaults (B_Denver, ``sample_logs/
B_Denver_jan.csv``, the library of ``BSEL_LIBRARY_DIR`` or ``policy_library/``) and check that the side-by-side
ranking table is there and that no error was shown. The cold session runs in a subprocess so that it is cold
whatever imported this module; the import of Streamlit and bsel is reported separately (``import_s``).

Prints the figures, then, last, one JSON line ``{"cold_s": .., "warm_s": .., ...}`` (target warm < 5 s).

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
        "--library", default=None, help="policy library folder (default: BSEL_LIBRARY_DIR or policy_library/)"
    )
    parser.add_argument("--repeats", type=int, default=2, help="warm sessions; the median is reported")
    args = parser.parse_args(argv)
    env = {**os.environ, "BSEL_BENCH_REPEATS": str(args.repeats)}
    if args.library:
        env["BSEL_LIBRARY_DIR"] = str(Path(args.library).resolve())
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
    library = env.get("BSEL_LIBRARY_DIR") or str(ROOT / "policy_library")
    result = {
        "cold_s": round(child["wall_s"], 2),
        "warm_s": round(warm[len(warm) // 2], 2),
        "warm_all_s": [round(w, 2) for w in child["warm_s"]],
        "import_s": round(child["import_s"], 2),
        "cold_process_s": round(process_s, 2),
        "n_policies": child["n_policies"],
        "building": "B_Denver",
        "logs": "sample_logs/B_Denver_jan.csv",
        "library": library,
        "harness": "streamlit AppTest (in-process, no browser)",
        "target_warm_s": 5.0,
    }
    print(f"cold session to Rankings: {result['cold_s']:.1f} s (+ {result['import_s']:.1f} s imports)")
    print(f"warm session to Rankings: {result['warm_s']:.2f} s (runs: {result['warm_all_s']})")
    print(f"{result['n_policies']} policies, 15 zones, 5 methods; {result['harness']}")
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
