"""Control-loop overhead: a January run of B_Denver under a callable controller vs. the bare simulation.

Both runs use the same patched model in the same process. The bare run registers no callback at all; the
controlled run reads every state and energy variable, calls a Python controller every step and actuates every
zone. Prints the figures, then one JSON line ``{"ratio": R, ...}`` (target R <= 1.3).
"""

from __future__ import annotations

import json
import statistics
import time

import numpy as np

from bsel.buildings import get_building
from bsel.sim import PatchOptions, build_runner
from bsel.sim.runner import energyplus_api


def bare_run(runner) -> float:
    """The same patched model with no callbacks and no variable requests; returns wall seconds."""
    import shutil
    import tempfile

    api = energyplus_api()
    state = api.state_manager.new_state()
    out = tempfile.mkdtemp(prefix="bsel-bench-")
    try:
        api.runtime.set_console_output_status(state, False)
        t0 = time.perf_counter()
        rc = api.runtime.run_energyplus(state, ["-w", str(runner.weather), "-d", out, str(runner.patched.path)])
        wall = time.perf_counter() - t0
    finally:
        api.state_manager.delete_state(state)
        shutil.rmtree(out, ignore_errors=True)
    if rc != 0:
        raise RuntimeError(f"bare run failed with exit code {rc}")
    return wall


def main(repeats: int = 3) -> dict:
    runner = build_runner(get_building("B_Denver"), PatchOptions(start="01-01", days=31))
    rng = np.random.default_rng(0)

    def controller(states, info):
        return 0.1 + 0.9 * rng.random(len(states))

    bare, controlled = [], []
    for i in range(repeats):
        bare.append(bare_run(runner))
        t0 = time.perf_counter()
        runner.run(controller)
        controlled.append(time.perf_counter() - t0)
        print(f"repeat {i + 1}: bare {bare[-1]:.2f} s, controlled {controlled[-1]:.2f} s", flush=True)
    b, c = statistics.median(bare), statistics.median(controlled)
    result = {
        "ratio": round(c / b, 3),
        "bare_s": round(b, 3),
        "controlled_s": round(c, 3),
        "repeats": repeats,
        "steps": runner.patched.n_steps,
        "zones": len(runner.zones),
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
