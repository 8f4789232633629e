"""The headroom reference: the same fixed minimum fraction in every zone, over a grid, next to the default.

What a pick should at least match before anyone calls it good: if no fixed value beats the building's own
controller, a policy that claims a large saving deserves suspicion; if a fixed value saves a lot, a pick that
saves less is leaving energy on the table.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bsel.objective import DEFAULT_OBJECTIVE, Objective, get_objective
from bsel.selection import Assignment
from bsel.validation.candidates import simulate_candidates
from bsel.validation.verdict import verdict

__all__ = ["DEFAULT_FRACTIONS", "BaselineReport", "anchor_offer", "baseline_report", "fixed_fraction_baseline"]

#: The grid of fixed minimum fractions, 0.1 ... 1.0.
DEFAULT_FRACTIONS: tuple[float, ...] = tuple(round(x, 1) for x in np.arange(0.1, 1.01, 0.1))


@dataclass
class BaselineReport:
    """The default controller and every fixed fraction over one period.

    Attributes
    ----------
    building, start, days : the run.
    objective : the objective the values are judged by.
    default : KPIs of the default controller (with ``objective_energy``).
    fixed : fraction -> KPIs (with ``objective_energy``) and the verdict against the default.
    best : the fraction with the lowest objective energy among those whose discomfort is within tolerance of
        the default's (``None`` when none beats the default).
    wall_s : wall-clock seconds.
    """

    building: str
    start: str
    days: int
    objective: Objective
    default: dict[str, float]
    fixed: dict[float, dict[str, Any]] = field(default_factory=dict)
    best: float | None = None
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """The ``bsel-baseline/1`` object (JSON-ready)."""
        return {
            "format": "bsel-baseline/1",
            "building": self.building,
            "start": self.start,
            "days": self.days,
            "objective": self.objective.to_dict(),
            "default": self.default,
            "fixed": [{"fraction": f, **v} for f, v in self.fixed.items()],
            "best": None if self.best is None else {"fraction": self.best, **self.fixed[self.best]},
            "wall_s": self.wall_s,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> BaselineReport:
        """Rebuild from :meth:`to_dict` (the last line of ``bsel baseline --json``)."""
        if data.get("format") != "bsel-baseline/1":
            raise ValueError(f"not a bsel-baseline/1 report (format {data.get('format')!r})")
        try:
            fixed = {float(row["fraction"]): {k: v for k, v in row.items() if k != "fraction"} for row in data["fixed"]}
            best = data["best"]
            return cls(
                building=str(data["building"]),
                start=str(data["start"]),
                days=int(data["days"]),
                objective=Objective.from_dict(data["objective"]),
                default=dict(data["default"]),
                fixed=fixed,
                best=None if best is None else float(best["fraction"]),
                wall_s=float(data.get("wall_s", 0.0)),
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"bsel-baseline/1 report: missing or malformed field {exc}") from None


def baseline_report(
    building: str,
    start: str,
    days: int,
    objective: str | Objective,
    default_kpis: Mapping[str, float],
    fixed_kpis: Mapping[float, Mapping[str, float]],
    *,
    tolerance: float = 0.05,
    discomfort_abs_tol_kh: float = 0.0,
) -> BaselineReport:
    """The report of simulated runs: ``default_kpis`` of the building's controller and ``fixed_kpis`` (fraction
    -> KPIs) of the fixed fractions over one period; judges each fraction and finds the best (see
    :class:`BaselineReport`)."""
    objective = get_objective(objective)
    default = dict(default_kpis)
    default["objective_energy"] = objective.energy(default)
    report = BaselineReport(building, start, int(days), objective, default)
    best, best_energy = None, None
    for f, values in sorted(fixed_kpis.items()):
        kpis = dict(values)
        kpis["objective_energy"] = objective.energy(kpis)
        v = verdict(
            default, kpis, objective=objective, tolerance=tolerance, discomfort_abs_tol_kh=discomfort_abs_tol_kh
        )
        report.fixed[float(f)] = {**kpis, "improvement": v["improvement"], "energy_change": v["energy_change"]}
        if v["improvement"] and (best_energy is None or kpis["objective_energy"] < best_energy):
            best, best_energy = float(f), kpis["objective_energy"]
    report.best = best
    return report


def fixed_fraction_baseline(
    spec,
    start: str = "01-01",
    days: int = 31,
    *,
    objective: str | Objective = DEFAULT_OBJECTIVE,
    fractions: tuple[float, ...] = DEFAULT_FRACTIONS,
    tolerance: float = 0.05,
    discomfort_abs_tol_kh: float = 0.0,
    workers: int | None = 2,
    ray_address: str | None = None,
) -> BaselineReport:
    """Simulate the default controller and each fixed fraction (in parallel) and find the best fixed one.

    The best is the fraction with the lowest objective energy among those the verdict calls an improvement
    over the default (energy saved, discomfort within ``tolerance``); ``best`` is ``None`` when none is.
    """
    import time

    t0 = time.perf_counter()
    objective = get_objective(objective)
    for f in fractions:
        if not 0.1 <= float(f) <= 1.0:
            raise ValueError(f"fixed fractions must lie in [0.1, 1]; got {f}")
    outputs = simulate_candidates(
        spec,
        start,
        days,
        assignments={"default": Assignment()},
        fractions={f"{float(f):.2f}": float(f) for f in fractions},
        workers=workers,
        ray_address=ray_address,
    )
    report = baseline_report(
        spec.key,
        start,
        days,
        objective,
        outputs["default"].kpis,
        {float(f): outputs[f"{float(f):.2f}"].kpis for f in fractions},
        tolerance=tolerance,
        discomfort_abs_tol_kh=discomfort_abs_tol_kh,
    )
    report.wall_s = time.perf_counter() - t0
    return report


def anchor_offer(data: Mapping[str, Mapping[str, Any]]) -> tuple[float, str] | None:
    """``(fraction, text)`` when a validation's best fixed fraction uses less objective energy than the assignment
    it would ship (the guarded one, else the selected one), ``None`` otherwise. ``data``: controller -> KPIs, with
    ``"best fixed fraction"`` (its KPIs and ``fraction``) when the baseline ran."""
    best = data.get("best fixed fraction")
    name = "guarded" if "guarded" in data else "selected"
    shipped = data.get(name)
    if not best or "fraction" not in best or not shipped:
        return None
    key = "objective_energy" if "objective_energy" in best and "objective_energy" in shipped else "total_kwh"
    if key not in best or key not in shipped or not float(best[key]) < float(shipped[key]):
        return None
    fraction = float(best["fraction"])
    what = "objective energy" if key == "objective_energy" else "HVAC energy"
    text = (
        f"A fixed fraction of {fraction:g} in every zone needs {float(best[key]):.1f} kWh of {what}, less than the "
        f"{name} assignment's {float(shipped[key]):.1f}. Selecting again anchored at it picks, in every zone, the "
        "library policy that acts most like it on the logged steps; validate that pick with the guard."
    )
    return fraction, text
