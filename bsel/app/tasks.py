"""Tasks the app runs in a worker process (:mod:`bsel.app.jobs`): each turns its JSON parameters into records,
calls the workflow that ``bsel`` calls too (:mod:`bsel.workflows`), reports progress through the callback it is
given and returns the workflow's result as JSON. No algorithm lives here: only presentation and job control."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from bsel.objective import DEFAULT_OBJECTIVE
from bsel.workflows.validate import BASELINE_PHASE, SHIPPED_PHASE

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
        if phase == BASELINE_PHASE:
            what = "simulating the same fixed fraction 0.1 ... 1.0 in every zone (reference, 10 runs in parallel)"
            self.progress(i + frac, total, what)
            return
        if phase == SHIPPED_PHASE:
            what = "simulating the assignment that ships, for its charts"
        elif phase == "guard":
            what = "checking each zone's policy (guard)"
        else:
            what = f"simulating the {phase} controller"
        self.progress(i + frac, total, f"{what} ({100 * frac:.0f} %)")


def _building(params: dict[str, Any]):
    from bsel.buildings import get_building

    if params.get("model_path"):
        return get_building(params["model_path"], params["weather_path"], float(params.get("north_axis_deg") or 0.0))
    return get_building(params["building"])


def _validate_options(params: dict[str, Any]):
    """The :class:`~bsel.workflows.validate.ValidateOptions` of a validation job's parameters."""
    from bsel.objective import Objective
    from bsel.workflows.validate import ValidateOptions

    rotate = bool(params.get("rotate", False))
    return ValidateOptions(
        start=str(params["start"]),
        days=int(params["days"]),
        objective=Objective.from_dict(params.get("objective") or {"name": DEFAULT_OBJECTIVE}),
        rotate=rotate,
        guard=bool(params.get("guard", True)) and not rotate,
        refine=bool(params.get("refine", True)) and not rotate,
        refine_budget=int(params.get("refine_budget", 300)),
        tolerance=float(params.get("tolerance", 0.05)),
        workers=int(params.get("workers", 2)),
        baseline=bool(params.get("baseline", False)),
        label=params.get("label"),
    )


def run_validation(params: dict[str, Any], progress: Callable[..., None]) -> dict[str, Any]:
    """EnergyPlus validation of a selection next to the building's default controller
    (:func:`bsel.workflows.validate.validate_selection`, as ``bsel validate``).

    ``params``: ``building`` (registry key) or ``model_path`` + ``weather_path``; ``selection`` (the
    ``bsel-selection/1`` dict); ``library_folders`` (``[name, folder]`` pairs,
    :func:`bsel.policies.sets.load_library_folders`); ``store_path``; ``start`` (``MM-DD``); ``days``; ``rotate``;
    optional ``label``, ``objective`` (an :meth:`bsel.objective.Objective.to_dict`; the default objective when
    absent), ``guard`` (on by default; not with rotation), ``refine`` (on by default; not with rotation) with
    ``refine_budget`` (simulations, 300 by default), ``tolerance`` (0.05), ``workers`` (2) and ``baseline`` (off
    by default: also simulate the same fixed minimum fraction 0.1 ... 1.0 in every zone and return its
    ``bsel-baseline/1`` report under ``baseline``). The runs are written to the store; the report
    (:meth:`bsel.workflows.validate.ValidationOutcome.to_dict`) is returned.
    """
    from bsel.policies.sets import load_library_folders
    from bsel.selection import Selection
    from bsel.store import ResultsStore
    from bsel.workflows.validate import validate_selection

    progress(0, 0, "loading the building model and the policy library")
    spec = _building(params)
    library = load_library_folders(params["library_folders"])
    store = ResultsStore(Path(params["store_path"]))
    options = _validate_options(params)
    n_phases = options.phases()
    progress(0, n_phases, "preparing the EnergyPlus model")
    outcome = validate_selection(
        spec,
        Selection.from_dict(params["selection"]),
        library,
        store,
        options,
        progress=PhaseProgress(progress, n_phases),
    )
    return outcome.to_dict()


def run_finetune(params: dict[str, Any], progress: Callable[..., None]) -> dict[str, Any]:
    """Fine-tuning in the building, the chosen references with the same budget, the flat lines and the guard
    (:mod:`bsel.workflows.finetune` and :mod:`bsel.workflows.baseline`, as ``bsel finetune``, ``bsel
    finetune-report`` and ``bsel validate``).

    ``params``: the building (as for :func:`run_validation`); ``selection`` (``bsel-selection/1`` dict);
    ``assignment`` (zone -> policy id: the guarded one when the selection was validated); ``library_folders``;
    ``store_path``; ``out_dir`` (the run folders go there, one per method); ``start`` (``MM-DD``); ``days``;
    ``episodes``; ``seed``; ``methods`` (names of :data:`bsel.policies.finetune.METHODS`; ``transfer`` first);
    ``objective`` (a name); ``logs_path`` (a log CSV, for the cloning methods).

    Returns the curves' summary against the default controller and the best fixed fraction, and, for the
    fine-tuned transfer, its guarded validation (the report Export needs) and its selection.
    """
    from bsel.logs import load_logs
    from bsel.objective import get_objective
    from bsel.policies.sets import load_library_folders
    from bsel.selection import Selection
    from bsel.store import ResultsStore
    from bsel.workflows.baseline import uniform_baseline
    from bsel.workflows.finetune import FinetuneOptions, check_finetuned, curves_summary, run_finetune
    from bsel.workflows.validate import ValidateOptions

    progress(0, 0, "loading the building model, the policy library and the logs")
    spec = _building(params)
    library = load_library_folders(params["library_folders"])
    store = ResultsStore(Path(params["store_path"]))
    selection = Selection.from_dict(params["selection"])
    assignment = {z: p for z, p in dict(params["assignment"]).items() if p}
    logs = load_logs(params["logs_path"]) if params.get("logs_path") else None
    options = FinetuneOptions(
        methods=tuple(params["methods"]),
        seeds=(int(params["seed"]),),
        start=str(params["start"]),
        days=int(params["days"]),
        episodes=int(params["episodes"]),
        objective=str(params["objective"]),
    )
    out_root = Path(params["out_dir"])
    units = len(options.methods) + 2  # each method, the flat lines, the guard
    runs = run_finetune(
        spec,
        selection,
        library,
        store,
        options,
        out_root,
        assignment=assignment,
        logs=logs,
        progress=lambda done, _total, message: progress(done, units, message),
    )
    progress(len(runs), units, "simulating the default controller and the fixed fractions")
    baseline = uniform_baseline(spec, options.start, options.days, options.objective, workers=1)
    summary = curves_summary(out_root, baseline)
    result: dict[str, Any] = {
        "out_dir": str(out_root),
        "summary": summary.table.to_dict("records"),
        "mean_curves": summary.mean_curves.reset_index().to_dict("records"),
        "default": summary.default,
        "best_fixed": summary.best_fixed,
        "best_fraction": summary.best_fraction,
    }
    transfer = next((r for r in runs if r.config.method == "transfer"), None)
    if transfer is not None:
        progress(len(runs) + 1, units, "checking the fine-tuned policies against the default controller (guard)")
        check = ValidateOptions(
            start=options.start,
            days=options.days,
            objective=get_objective(options.objective),
            refine=False,
            label="fine-tuned",
        )
        tuned, checked = check_finetuned(spec, selection, transfer, store, check, assignment=assignment)
        result["transfer_folder"] = str(transfer.folder)
        result["selection"] = tuned.to_dict()
        result["validation"] = checked.to_dict()
    progress(units, units, "done")
    return result
