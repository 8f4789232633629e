"""Validation as one job: the selection (or a guarded assignment) simulated against the building's own
controller, refined in the model first, checked by the guard, and optionally beside the fixed-fraction
reference. ``bsel validate`` and the app's Validation page (its background job) both run
:func:`validate_selection`.

Every run is in the results store: the default, the pick, the refinement's candidates and, when the guard ships an
assignment that no stored validation run holds (it refined the pick or handed zones back), one run of that
assignment with its time series (controller :data:`SHIPPED_CONTROLLER`), so that what ships is charted as it
runs, never stood in for by the raw pick."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from bsel.objective import Objective, get_objective
from bsel.selection import Assignment, Selection
from bsel.validation import ValidationReport, validate
from bsel.validation.baseline import BaselineReport, fixed_fraction_baseline

__all__ = [
    "BASELINE_PHASE",
    "SHIPPED_CONTROLLER",
    "SHIPPED_PHASE",
    "ValidateOptions",
    "ValidationOutcome",
    "shipped_run_needed",
    "store_shipped_run",
    "validate_selection",
]

#: The phase name :func:`validate_selection` reports while it simulates the fixed-fraction reference.
BASELINE_PHASE = "reference"
#: The phase name :func:`validate_selection` reports while it simulates the shipped assignment for the store.
SHIPPED_PHASE = "shipped"
#: The stored run's controller name of the assignment the guard ships (kind ``validation``, the validation's group).
SHIPPED_CONTROLLER = "guarded"


@dataclass(frozen=True)
class ValidateOptions:
    """How to validate.

    Attributes
    ----------
    start, days : the simulated period (``MM-DD``, days).
    objective : what the verdict judges by (the ``site`` objective by default).
    rotate : policy rotation: reselect each month from its simulated logs (no guard, no refinement).
    guard : hand zones whose policy does not help back to the building's controller.
    refine : refine the pick in the model first (a coordinate search of each zone's default, constant fractions
        and its policy); never for a guarded :class:`~bsel.selection.Assignment`, which is checked as it is.
    refine_budget : most simulations the refinement may use.
    tolerance : allowed relative rise of discomfort (the verdict, the guard, the refinement, the reference).
    workers : parallel simulations of the refinement, the guard and the reference (0: in this process).
    ray_address : a Ray cluster to run them on (``None``: local processes).
    baseline : also simulate the same fixed fraction 0.1 ... 1.0 in every zone (the reference).
    label : the stored runs' label.
    """

    start: str = "01-15"
    days: int = 14
    objective: Objective = field(default_factory=get_objective)
    rotate: bool = False
    guard: bool = True
    refine: bool = True
    refine_budget: int = 300
    tolerance: float = 0.05
    workers: int = 2
    ray_address: str | None = None
    baseline: bool = False
    label: str | None = None

    def phases(self) -> int:
        """How many phases :func:`validate_selection` reports to its progress callback (for a progress bar):
        the default and the selected runs, the refinement, the guard, the shipped assignment's stored run (when
        the guard ships something no stored run holds) and the reference (with rotation: the default and one per
        calendar month)."""
        if self.rotate:
            from bsel.validation.rotation import calendar_periods

            n = 1 + len(calendar_periods(self.start, self.days))
        else:
            n = 2 + 2 * int(self.guard) + int(self.refine)
        return n + int(self.baseline)


@dataclass
class ValidationOutcome:
    """What :func:`validate_selection` returns: the report and, with ``baseline``, the reference."""

    report: ValidationReport
    baseline: BaselineReport | None = None

    def to_dict(self) -> dict[str, Any]:
        """The ``bsel-validation/1`` object (``bsel validate --out``), with the reference's ``bsel-baseline/1``
        object under ``baseline`` when it ran."""
        data = self.report.to_dict()
        if self.baseline is not None:
            data["baseline"] = self.baseline.to_dict()
        return data


def validate_selection(
    spec,
    selection: Selection | Assignment,
    library,
    store,
    options: ValidateOptions,
    progress: Callable[[str, int, int], None] | None = None,
) -> ValidationOutcome:
    """Validate a selection (or a guarded assignment) in the building's model.

    Parameters
    ----------
    spec : the :class:`~bsel.buildings.BuildingSpec`.
    selection : a :class:`~bsel.selection.Selection` (refined when ``options.refine``) or the guarded
        :class:`~bsel.selection.Assignment` of an earlier validation (simulated as it is).
    library : the :class:`~bsel.policies.PolicyLibrary` holding the selected policies.
    store : a :class:`~bsel.store.ResultsStore` (every run is recorded) or ``None``.
    options : :class:`ValidateOptions`.
    progress : ``progress(phase, step, n_steps)``, as :func:`bsel.validation.validate` reports it; the shipped
        assignment's run (:func:`store_shipped_run`) reports :data:`SHIPPED_PHASE` about once per simulated day,
        the reference :data:`BASELINE_PHASE` once, at step 0 of 1, before it starts.
    """
    refine = options.refine and not options.rotate and isinstance(selection, Selection)
    report = validate(
        spec,
        selection,
        library,
        start=options.start,
        days=options.days,
        store=store,
        rotate=options.rotate,
        tolerance=options.tolerance,
        objective=options.objective,
        guard=options.guard and not options.rotate,
        guard_workers=options.workers,
        refine=refine,
        refine_budget=options.refine_budget,
        ray_address=options.ray_address,
        progress=progress,
        label=options.label,
    )
    if store is not None and report.guarded is not None:
        shipped = store_shipped_run(
            spec,
            library,
            report,
            store,
            label=options.label,
            progress=(lambda k, n: progress(SHIPPED_PHASE, k, n)) if progress is not None else None,
        )
        if shipped is not None:
            report.run_ids[SHIPPED_CONTROLLER] = shipped
    reference = None
    if options.baseline:
        if progress is not None:
            progress(BASELINE_PHASE, 0, 1)
        reference = fixed_fraction_baseline(
            spec,
            options.start,
            options.days,
            objective=options.objective,
            tolerance=options.tolerance,
            workers=options.workers,
            ray_address=options.ray_address,
        )
    return ValidationOutcome(report, reference)


def _held(assignment: Mapping[str, str | None]) -> frozenset:
    """An assignment without its zones at the building's own controller (they run the same either way)."""
    return frozenset((z, p) for z, p in assignment.items() if p is not None)


def shipped_run_needed(report: ValidationReport) -> bool:
    """Whether the assignment the guard ships has no stored validation run of its own: it is neither the pick
    as it was simulated (the selected run) nor the building's own controller everywhere (the default run)."""
    if report.guarded is None:
        return False
    shipped = _held(report.guarded.assignment)
    return bool(shipped) and shipped != _held(report.assignment)


def store_shipped_run(
    spec,
    library,
    report: ValidationReport,
    store,
    *,
    label: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> str | None:
    """Simulate the assignment the guard ships over the validated period and store it, with its KPIs, per-zone
    results and time series, in the validation's group (kind ``validation``, controller
    :data:`SHIPPED_CONTROLLER`); the guard's and the refinement's own runs are kept without time series.

    Parameters
    ----------
    spec : the :class:`~bsel.buildings.BuildingSpec` that was validated.
    library : the :class:`~bsel.policies.PolicyLibrary` the shipped policies belong to.
    report : the :class:`~bsel.validation.ValidationReport` of :func:`bsel.validation.validate` with the guard.
    store : the :class:`~bsel.store.ResultsStore` the validation's runs are in.
    label : the stored run's label (the validation's).
    progress : ``progress(step, n_steps)``, about once per simulated day.

    Returns
    -------
    The stored run's id, or ``None`` when no run is needed (:func:`shipped_run_needed`: the selected or the
    default run already is the shipped assignment).
    """
    if not shipped_run_needed(report):
        return None
    import tempfile

    from bsel.sim import PatchOptions, build_runner
    from bsel.validation.controllers import AssignmentController, resolve_assignment, resolve_fixed
    from bsel.validation.validate import run_stored

    shipped = Assignment({z: p for z, p in report.guarded.assignment.items() if p is not None})
    with tempfile.TemporaryDirectory(prefix="bsel-model-") as work_dir:
        runner = build_runner(spec, PatchOptions(start=report.start, days=int(report.days)), work_dir)
        zones = list(runner.zones)
        controller = AssignmentController(
            library, resolve_assignment(library, shipped, zones), resolve_fixed(shipped, zones)
        )
        ids = {z: report.guarded.assignment.get(z) for z in zones}
        config = {
            "building": spec.key,
            "model": spec.model_path.name,
            "weather": spec.weather_path.name,
            "start": report.start,
            "days": int(report.days),
            "controllable": True,
            "rotate": False,
            "assignment": ids,
            "library": str(getattr(library, "directory", "")),
            "objective": report.objective.to_dict(),
            "shipped": True,
        }
        _, run_id = run_stored(
            store, "validation", spec.key, SHIPPED_CONTROLLER, config, report.group_id, label,
            lambda: runner.run(controller, progress=progress), ids, True,
        )  # fmt: skip
    return run_id
