"""Selection as one job: the two-step selection of a policy per zone from the building's logs, or, anchored, the
library policy acting most like a fixed fraction. ``bsel select`` and the app's Selection page both run
:func:`select_policies`; :func:`best_fixed_anchor` is ``bsel select --anchor best``."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from bsel.objective import Objective
from bsel.selection import Selection, SelectionConfig
from bsel.selection import select as two_step_select

__all__ = ["AnchorChoice", "best_fixed_anchor", "select_policies"]


def select_policies(
    spec,
    library,
    logs,
    config: SelectionConfig,
    zones: Sequence[str] | None = None,
) -> Selection:
    """The :class:`~bsel.selection.Selection` of every zone of ``logs`` (or of ``zones``).

    Parameters
    ----------
    spec : the :class:`~bsel.buildings.BuildingSpec` the logs come from (its key and model fingerprint are
        recorded, so validation and export can check the building); ``None`` records no building.
    library : the :class:`~bsel.policies.PolicyLibrary` to choose from.
    logs : the building's :class:`~bsel.logs.LogTable`.
    config : the :class:`~bsel.selection.SelectionConfig` (methods of the two steps, objective, top-k, seed,
        anchor).
    zones : only these zones (default: every zone of the logs).
    """
    return two_step_select(
        library,
        logs,
        config,
        zones=list(zones) if zones else None,
        building="" if spec is None else spec.key,
        fingerprint=None if spec is None else spec.fingerprint,
    )


@dataclass(frozen=True)
class AnchorChoice:
    """The best fixed fraction over the logged period, the anchor of ``bsel select --anchor best``.

    Attributes
    ----------
    start, days : the simulated period (the logs' first day, whole days covering them).
    fraction : the best fixed minimum fraction in every zone, ``None`` when none beats the controller.
    energy_change : the fraction's relative change of the objective energy against the controller (``None``
        without a fraction).
    """

    start: str
    days: int
    fraction: float | None
    energy_change: float | None

    @property
    def period(self) -> str:
        """The period in words."""
        return f"{self.days} days from {self.start} (the logged period)"


def best_fixed_anchor(spec, logs, objective: str | Objective, workers: int = 2) -> AnchorChoice:
    """Simulate the same fixed fraction in every zone over the logged period
    (:func:`bsel.validation.baseline.fixed_fraction_baseline`) and return the best as an anchor."""
    from bsel.validation.baseline import fixed_fraction_baseline

    start, days = logs.start.strftime("%m-%d"), max(1, math.ceil(logs.days))
    report = fixed_fraction_baseline(spec, start, days, objective=objective, workers=workers)
    if report.best is None:
        return AnchorChoice(start, days, None, None)
    return AnchorChoice(start, days, float(report.best), report.fixed[report.best]["energy_change"])
