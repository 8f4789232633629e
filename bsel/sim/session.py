"""Convenience: a ready runner for a building spec and patch options (patched copy in a temporary folder)."""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
import weakref
from pathlib import Path

from bsel.sim.patch import PatchOptions, patch_model
from bsel.sim.runner import SimulationRunner


def build_runner(spec, options: PatchOptions, work_dir: str | Path | None = None) -> SimulationRunner:
    """Patch ``spec``'s model with ``options`` (plus the spec's rotation) and return a runner for it.

    ``spec`` is a :class:`bsel.buildings.BuildingSpec`. Without ``work_dir`` the patched copy lives in a temporary
    folder removed when the runner is garbage-collected.
    """
    model = spec.load()
    if spec.north_axis_deg:
        options = dataclasses.replace(options, north_axis_deg=options.north_axis_deg + spec.north_axis_deg)
    own_dir = work_dir is None
    folder = Path(tempfile.mkdtemp(prefix="bsel-model-")) if own_dir else Path(work_dir)
    patched = patch_model(model, options, folder)
    runner = SimulationRunner(patched, spec.weather_path)
    if own_dir:
        weakref.finalize(runner, shutil.rmtree, str(folder), True)
    return runner
