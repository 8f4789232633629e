"""User-level jobs, each one function on typed records: the command line (:mod:`bsel.cli`) and the app's
background jobs (:mod:`bsel.app.tasks`) both call these and only format what they return.

- :mod:`~bsel.workflows.select`: the two-step selection (or an anchor at a fixed fraction) from logs.
- :mod:`~bsel.workflows.validate`: a selection simulated against the building's controller, with the refinement
  in the model, the guard, the stored run of what ships and, optionally, the fixed-fraction reference.
- :mod:`~bsel.workflows.baseline`: the references: one fixed fraction in every zone, or per-zone constants.
- :mod:`~bsel.workflows.finetune`: fine-tuning in the target building and the reference methods.
- :mod:`~bsel.workflows.export`: the deployable zip of ONNX models.

Records go in and come out (:class:`~bsel.buildings.BuildingSpec`, :class:`~bsel.selection.Selection`,
:class:`~bsel.policies.PolicyLibrary`, :class:`~bsel.store.ResultsStore`, the option dataclasses here); JSON
is read and written only by the front ends, through the records' ``to_dict`` / ``from_dict``.
"""

from bsel.workflows.baseline import PerZoneReference, per_zone_baseline, uniform_baseline
from bsel.workflows.export import export_picks
from bsel.workflows.finetune import FinetuneOptions, FinetuneRun, run_finetune
from bsel.workflows.select import AnchorChoice, best_fixed_anchor, select_policies
from bsel.workflows.validate import ValidateOptions, ValidationOutcome, validate_selection

__all__ = [
    "AnchorChoice",
    "FinetuneOptions",
    "FinetuneRun",
    "PerZoneReference",
    "ValidateOptions",
    "ValidationOutcome",
    "best_fixed_anchor",
    "export_picks",
    "per_zone_baseline",
    "run_finetune",
    "select_policies",
    "uniform_baseline",
    "validate_selection",
]
