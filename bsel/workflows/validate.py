"""Validation as one job: the selection (or a guarded assignment) simulated against the building's own
controller, refined in the model first, checked by the guard, and optionally beside the fixed-fraction
reference. ``bsel validate`` and the app's Validation page (its background job) both run
:func:`validate_selection`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from bsel.objective import Objective, get_objective
from bsel.selection import Assignment, Selection
from bsel.validation import ValidationReport, validate
from bsel.validation.baseline import BaselineReport, fixed_fraction_baseline

__all__ = ["BASELINE_PHASE", "ValidateOptions", "ValidationOutcome", "validate_selection"]

#: The phase name :func:`validate_selection` reports while it simulates the fixed-fraction reference.
BASELINE_PHASE = "reference"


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
        the default and the selected runs, the refinement, the guard and the reference (with rotation: the
        default and one per calendar month)."""
        if self.rotate:
            from bsel.validation.rotation import calendar_periods

            n = 1 + len(calendar_periods(self.start, self.days))
        else:
            n = 2 + int(self.guard) + int(self.refine)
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
    progress : ``progress(phase, step, n_steps)``, as :func:`bsel.validation.validate` reports it; the reference
        reports the phase :data:`BASELINE_PHASE` once, at step 0 of 1, before it starts.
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
