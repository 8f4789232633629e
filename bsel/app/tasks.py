"""Tasks the app runs in a worker process (:mod:`bsel.app.jobs`): each builds the library objects from JSON
parameters and calls bsel, reporting progress through the callback it is given."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["PhaseProgress", "run_validation"]


class PhaseProgress:
    """Turns ``progress(phase, step, n_steps)`` of consecutive phases into overall ``progress(done, total, msg)``.

    Each phase counts as one unit of ``total = n_phases``; a phase is placed in the order it first reports.
    """

    def __init__(self, progress: Callable[..., None], n_phases: int) -> None:
        self.progress = progress
        self.n_phases = max(1, int(n_phases))
        self.phases: list[str] = []

    def __call__(self, phase: str, step: int, n_steps: int) -> None:
        if phase not in self.phases:
            self.phases.append(phase)
        i = self.phases.index(phase)
        frac = min(1.0, step / n_steps) if n_steps else 0.0
        total = max(self.n_phases, len(self.phases))
        what = "checking each zone's policy (guard)" if phase == "guard" else f"simulating the {phase} controller"
        self.progress(i + frac, total, f"{what} ({100 * frac:.0f} %)")


def _building(params: dict[str, Any]):
    from bsel.buildings import get_building

    if params.get("model_path"):
        return get_building(params["model_path"], params["weather_path"], float(params.get("north_axis_deg") or 0.0))
    return get_building(params["building"])


def run_validation(params: dict[str, Any], progress: Callable[..., None]) -> dict[str, Any]:
    """EnergyPlus validation of a selection next to the building's default controller.

    ``params``: ``building`` (registry key) or ``model_path`` + ``weather_path``; ``selection`` (the
    ``bsel-selection/1`` dict); ``library_dir``; ``store_path``; ``start`` (``MM-DD``); ``days``; ``rotate``;
    optional ``label``, ``objective`` (an :meth:`bsel.objective.Objective.to_dict`; ``site`` by default) and
    ``guard`` (on by default; not with rotation) and ``baseline`` (off by default: also simulate the same fixed
    minimum fraction 0.1 ... 1.0 in every zone, :func:`bsel.validation.baseline.fixed_fraction_baseline`, and
    return its ``bsel-baseline/1`` report under ``baseline``). The runs with their KPIs, zone results and time
    series are written to the store by :func:`bsel.validation.validate`; the report is returned as JSON.
    """
    from bsel.objective import Objective
    from bsel.policies import PolicyLibrary
    from bsel.store import ResultsStore
    from bsel.validation import validate

    progress(0, 0, "loading the building model and the policy library")
    spec = _building(params)
    library = PolicyLibrary.load(Path(params["library_dir"]))
    store = ResultsStore(Path(params["store_path"]))
    start, days, rotate = str(params["start"]), int(params["days"]), bool(params.get("rotate", False))
    guard = bool(params.get("guard", True)) and not rotate
    objective = Objective.from_dict(params.get("objective") or {"name": "site"})
    baseline = bool(params.get("baseline", False))
    n_phases = 3 if guard else 2
    if rotate:
        from bsel.validation.rotation import calendar_periods

        n_phases = 1 + len(calendar_periods(start, days))
    n_phases += int(baseline)
    progress(0, n_phases, "preparing the EnergyPlus model")
    phases = PhaseProgress(progress, n_phases)
    report = validate(
        spec,
        params["selection"],
        library,
        start,
        days,
        store,
        rotate=rotate,
        progress=phases,
        label=params.get("label"),
        objective=objective,
        guard=guard,
    )
    if hasattr(report, "to_dict"):
        out = report.to_dict()
    else:
        out = report.to_json()
        out = json.loads(out) if isinstance(out, str) else out
    if baseline:
        from bsel.validation.baseline import fixed_fraction_baseline

        what = "simulating the same fixed fraction 0.1 ... 1.0 in every zone (reference, 10 runs in parallel)"
        progress(n_phases - 1, n_phases, what)  # the reference is the last phase
        reference = fixed_fraction_baseline(spec, start, days, objective=objective, workers=2)
        out["baseline"] = reference.to_dict()
    return out
