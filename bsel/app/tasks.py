"""Tasks the app runs in a worker process (:mod:`bsel.app.jobs`): each builds the library objects from JSON
parameters and calls bsel, reporting progress through the callback it is given."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["PhaseProgress", "run_finetune", "run_validation"]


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
        if phase == "refinement":
            self.progress(i + frac, total, f"refining in the model: {step} of at most {n_steps} simulations")
            return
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
    ``bsel-selection/1`` dict); ``library_folders`` (``[name, folder]`` pairs,
    :func:`bsel.policies.sets.load_library_folders`); ``store_path``; ``start`` (``MM-DD``); ``days``; ``rotate``;
    optional ``label``, ``objective`` (an :meth:`bsel.objective.Objective.to_dict`; ``site`` by default) and
    ``guard`` (on by default; not with rotation), ``refine`` (on by default; not with rotation) with
    ``refine_budget`` (simulations, 300 by default) and ``baseline`` (off by default: also simulate the same fixed
    minimum fraction 0.1 ... 1.0 in every zone, :func:`bsel.validation.baseline.fixed_fraction_baseline`, and
    return its ``bsel-baseline/1`` report under ``baseline``). The runs with their KPIs, zone results and time
    series are written to the store by :func:`bsel.validation.validate`; the report is returned as JSON.
    """
    from bsel.objective import Objective
    from bsel.policies.sets import load_library_folders
    from bsel.selection import Selection
    from bsel.store import ResultsStore
    from bsel.validation import validate

    progress(0, 0, "loading the building model and the policy library")
    spec = _building(params)
    library = load_library_folders(params["library_folders"])
    store = ResultsStore(Path(params["store_path"]))
    start, days, rotate = str(params["start"]), int(params["days"]), bool(params.get("rotate", False))
    guard = bool(params.get("guard", True)) and not rotate
    objective = Objective.from_dict(params.get("objective") or {"name": "site"})
    baseline = bool(params.get("baseline", False))
    refine = bool(params.get("refine", True)) and not rotate
    n_phases = (3 if guard else 2) + int(refine)
    if rotate:
        from bsel.validation.rotation import calendar_periods

        n_phases = 1 + len(calendar_periods(start, days))
    n_phases += int(baseline)
    progress(0, n_phases, "preparing the EnergyPlus model")
    phases = PhaseProgress(progress, n_phases)
    report = validate(
        spec,
        Selection.from_dict(params["selection"]),
        library,
        start,
        days,
        store,
        rotate=rotate,
        progress=phases,
        label=params.get("label"),
        objective=objective,
        guard=guard,
        refine=refine,
        refine_budget=int(params.get("refine_budget", 300)),
    )
    out = report.to_dict()
    if baseline:
        from bsel.validation.baseline import fixed_fraction_baseline

        what = "simulating the same fixed fraction 0.1 ... 1.0 in every zone (reference, 10 runs in parallel)"
        progress(n_phases - 1, n_phases, what)  # the reference is the last phase
        reference = fixed_fraction_baseline(spec, start, days, objective=objective, workers=2)
        out["baseline"] = reference.to_dict()
    return out


def run_finetune(params: dict[str, Any], progress: Callable[..., None]) -> dict[str, Any]:
    """Fine-tuning in the building, the chosen references with the same budget, the flat lines and the guard.

    ``params``: the building (as for :func:`run_validation`); ``selection`` (``bsel-selection/1`` dict);
    ``assignment`` (zone -> policy id: the guarded one when the selection was validated); ``library_folders``;
    ``store_path``; ``out_dir`` (the run folders go there, one per method); ``start`` (``MM-DD``); ``days``;
    ``episodes``; ``seed``; ``methods`` (names of :data:`bsel.policies.finetune.METHODS`; ``transfer`` first);
    ``objective`` (a name); ``logs_path`` (a log CSV, for the cloning methods).

    Returns the curves' summary against the default controller and the best fixed fraction, and, for the
    fine-tuned transfer, its guarded validation (the report Export needs) and its selection.
    """
    from bsel.logs import load_logs
    from bsel.policies import PolicyLibrary
    from bsel.policies.curves import load_curves, summarise_curves
    from bsel.policies.finetune import FinetuneConfig, finetune, finetuned_selection
    from bsel.policies.sets import load_library_folders
    from bsel.selection import Selection
    from bsel.store import ResultsStore
    from bsel.validation import validate
    from bsel.validation.baseline import fixed_fraction_baseline

    progress(0, 0, "loading the building model, the policy library and the logs")
    spec = _building(params)
    library = load_library_folders(params["library_folders"])
    store = ResultsStore(Path(params["store_path"]))
    selection = Selection.from_dict(params["selection"])
    assignment = {z: p for z, p in dict(params["assignment"]).items() if p}
    logs = load_logs(params["logs_path"]) if params.get("logs_path") else None
    start, days, episodes = str(params["start"]), int(params["days"]), int(params["episodes"])
    methods = list(params["methods"])
    out_root = Path(params["out_dir"])
    units = len(methods) + 2  # each method, the flat lines, the guard

    for i, method in enumerate(methods):
        config = FinetuneConfig(
            start=start,
            days=days,
            episodes=episodes,
            objective=str(params["objective"]),
            seed=int(params["seed"]),
            method=method,
        )

        def report(done, total, message, i=i, method=method):
            progress(i + (done / total if total else 0.0), units, f"{method}: {message} of {total}")

        finetune(
            spec,
            assignment,
            library,
            config,
            out_root / f"{method}_s{config.seed}",
            logs=logs,
            store=store,
            progress=report,
        )
    progress(len(methods), units, "simulating the default controller and the fixed fractions")
    baseline = fixed_fraction_baseline(spec, start, days, objective=str(params["objective"]), workers=1)
    summary = summarise_curves(load_curves(out_root), baseline)
    result: dict[str, Any] = {
        "out_dir": str(out_root),
        "summary": summary.table.to_dict("records"),
        "mean_curves": summary.mean_curves.reset_index().to_dict("records"),
        "default": summary.default,
        "best_fixed": summary.best_fixed,
        "best_fraction": summary.best_fraction,
    }
    if "transfer" in methods:
        folder = out_root / f"transfer_s{int(params['seed'])}"
        tuned = finetuned_selection(selection, assignment, folder, spec.load().zone_names)
        progress(len(methods) + 1, units, "checking the fine-tuned policies against the default controller (guard)")
        checked = validate(
            spec,
            tuned,
            PolicyLibrary.load(folder),
            start,
            days,
            store,
            objective=str(params["objective"]),
            guard=True,
            label="fine-tuned",
        )
        result["transfer_folder"] = str(folder)
        result["selection"] = tuned.to_dict()
        result["validation"] = checked.to_dict()
    progress(units, units, "done")
    return result
