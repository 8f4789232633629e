"""The references a pick is judged against, as jobs: the same fixed fraction in every zone over a grid
(:func:`uniform_baseline`, ``bsel baseline``) and per-zone constant fractions found by a coordinate search
(:func:`per_zone_baseline`, ``bsel baseline --per-zone``)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from bsel.objective import Objective
from bsel.validation.baseline import DEFAULT_FRACTIONS, BaselineReport, fixed_fraction_baseline
from bsel.validation.refine import RefineResult, per_zone_reference

__all__ = ["PER_ZONE_FORMAT", "PerZoneReference", "per_zone_baseline", "uniform_baseline"]

#: The ``format`` of :meth:`PerZoneReference.to_dict`.
PER_ZONE_FORMAT = "bsel-per-zone-reference/1"


def uniform_baseline(
    spec,
    start: str,
    days: int,
    objective: str | Objective,
    *,
    fractions: Sequence[float] = DEFAULT_FRACTIONS,
    tolerance: float = 0.05,
    workers: int = 2,
    ray_address: str | None = None,
) -> BaselineReport:
    """The default controller and the same fixed minimum fraction in every zone, for every value of
    ``fractions`` (:func:`bsel.validation.baseline.fixed_fraction_baseline`)."""
    return fixed_fraction_baseline(
        spec,
        start,
        days,
        objective=objective,
        fractions=tuple(fractions),
        tolerance=tolerance,
        workers=workers,
        ray_address=ray_address,
    )


@dataclass
class PerZoneReference:
    """The per-zone reference: one constant fraction per zone, searched from the best uniform one.

    Attributes
    ----------
    building, start, days : the run.
    objective : the objective it minimises.
    result : the search (:class:`~bsel.validation.refine.RefineResult`: assignment, KPIs, runs, sweeps).
    default : KPIs of the building's own controller over the period (with ``objective_energy``).
    energy_change : the search's relative change of the objective energy against the controller.
    floors : zone -> the model's own constant minimum fraction (``None``: a scheduled minimum).
    cpu : the CPU model the search ran on; wall_s : its wall-clock seconds.
    """

    building: str
    start: str
    days: int
    objective: Objective
    result: RefineResult
    default: dict[str, float]
    energy_change: float
    floors: dict[str, float | None]
    cpu: str
    wall_s: float

    def to_dict(self) -> dict[str, Any]:
        """The ``bsel-per-zone-reference/1`` object (the JSON last line of ``bsel baseline --per-zone``)."""
        return {
            "format": PER_ZONE_FORMAT,
            "building": self.building,
            "start": self.start,
            "days": int(self.days),
            "objective": self.objective.to_dict(),
            "default": self.default,
            "energy_change": self.energy_change,
            "cpu": self.cpu,
            **self.result.to_dict(),
            "wall_s": self.wall_s,
        }


def per_zone_baseline(
    spec,
    start: str,
    days: int,
    objective: Objective,
    *,
    tolerance: float = 0.05,
    workers: int = 2,
    max_runs: int = 300,
    store=None,
    ray_address: str | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> PerZoneReference:
    """Search per-zone constant fractions (:func:`bsel.validation.refine.per_zone_reference`), every run
    recorded in ``store`` when given; ``progress(runs, budget, what)`` as the runs finish."""
    from bsel.provenance import cpu_model

    t0 = time.perf_counter()
    result, default = per_zone_reference(
        spec,
        start,
        days,
        objective=objective,
        tolerance=tolerance,
        workers=workers,
        max_runs=max_runs,
        store=store,
        ray_address=ray_address,
        progress=progress,
    )
    wall = time.perf_counter() - t0
    change = (result.kpis["objective_energy"] - default["objective_energy"]) / abs(default["objective_energy"])
    return PerZoneReference(
        building=spec.key,
        start=start,
        days=int(days),
        objective=objective,
        result=result,
        default=default,
        energy_change=change,
        floors={z.name: z.min_flow_fraction for z in spec.load().zones},
        cpu=cpu_model(),
        wall_s=wall,
    )
