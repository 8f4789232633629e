"""Export as one job: the selected policies as ONNX models with a manifest, the guarded assignment when a
validation report is given. ``bsel export`` and the app's Export and Fine-tune pages run :func:`export_picks`."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from bsel.selection import Selection, export_selection

__all__ = ["export_picks"]


def export_picks(
    selection: Selection | Mapping[str, Any] | str | os.PathLike[str],
    library,
    out_zip: str | os.PathLike[str],
    *,
    validation: Mapping[str, Any] | None = None,
    allow_unvalidated: bool = False,
    zones: Iterable[str] | None = None,
) -> Path:
    """Write the deployable zip of ``selection``'s policies from ``library``; returns its path.

    Parameters
    ----------
    selection : the :class:`~bsel.selection.Selection` (or its ``bsel-selection/1`` object or file).
    library : the :class:`~bsel.policies.PolicyLibrary` holding its policies.
    out_zip : the zip to write.
    validation : the ``bsel-validation/1`` report of this selection (:meth:`ValidationOutcome.to_dict
        <bsel.workflows.validate.ValidationOutcome.to_dict>`): its guarded assignment is exported, zones the
        guard handed back stay with the building's own controller.
    allow_unvalidated : export without a report (the manifest says so); without it and without a report,
        ``ValueError``.
    zones : only these zones (default: all of the selection's).
    """
    return export_selection(
        selection,
        library,
        out_zip,
        zones=None if zones is None else list(zones),
        validation=validation,
        allow_unvalidated=allow_unvalidated,
    )
