"""The guard: never hand out an assignment that its own validation shows worse than the building's controller.

After the default and the selected assignment have been simulated, the guard asks of every zone that runs a
policy whether that policy helps: it simulates the assignment with that one zone handed back to the default
controller (one run per such zone, in parallel). A zone whose removal does not worsen the objective value
(weighted HVAC energy plus the comfort weight times discomfort) is reverted. The assignment of the zones that
remain is simulated once more. The guarded assignment is the best of (selected, the one with the kept zones) that
the verdict calls an improvement over the default (energy saved, discomfort within tolerance), and the default
controller in every zone when neither is. At most Z + 1 extra runs for Z zones with a policy.

Zones whose own minimum fraction lies below the library's action range (0.1) cannot be reproduced by any
policy; they are listed, and keep a policy only when the runs above show it helps.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bsel.objective import DEFAULT_OBJECTIVE, Objective, get_objective
from bsel.selection import Assignment
from bsel.spaces import ACTION_LOW
from bsel.validation.candidates import simulate_candidates
from bsel.validation.verdict import verdict

__all__ = ["GuardResult", "guard_assignment", "guard_of_converged_search", "guarded_assignment"]

#: The format of the report :func:`guarded_assignment` reads (``bsel validate --out``).
VALIDATION_FORMAT = "bsel-validation/1"


@dataclass
class GuardResult:
    """What the guard decided.

    Attributes
    ----------
    assignment : zone -> policy id, ``None`` for zones handed back to the default controller.
    kpis : KPIs of the guarded assignment (the default's when every zone was reverted).
    verdict : the guarded assignment against the default (:func:`bsel.validation.verdict`).
    reverted : zone -> why it was handed back.
    notes : zone -> a remark (e.g. its own minimum fraction lies below the library's range).
    choice : ``"selected"`` (the pick as it was), ``"kept zones"`` or ``"default"``.
    runs : extra simulations used.
    wall_s : wall-clock seconds.
    """

    assignment: dict[str, str | None]
    kpis: dict[str, float]
    verdict: dict[str, Any]
    reverted: dict[str, str] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)
    choice: str = "selected"
    runs: int = 0
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "assignment": dict(self.assignment),
            "kpis": dict(self.kpis),
            "verdict": dict(self.verdict),
            "reverted": dict(self.reverted),
            "notes": dict(self.notes),
            "choice": self.choice,
            "runs": self.runs,
            "wall_s": self.wall_s,
        }


def guard_assignment(
    spec,
    library,
    assignment: Assignment,
    default_kpis: dict[str, float],
    selected_kpis: dict[str, float],
    start: str,
    days: int,
    *,
    objective: str | Objective = DEFAULT_OBJECTIVE,
    tolerance: float = 0.05,
    discomfort_abs_tol_kh: float = 0.0,
    workers: int | None = 2,
    ray_address: str | None = None,
    controllable: bool = True,
) -> GuardResult:
    """Hand back to the default controller every zone whose policy does not help (see the module docstring)."""
    t0 = time.perf_counter()
    objective = get_objective(objective)
    record, assignment = assignment, assignment.assignment()
    model = spec.load()
    notes = {
        z.name: (
            f"its own minimum fraction {z.min_flow_fraction:g} lies below the library's range "
            f"({ACTION_LOW:g}); no policy can reproduce it"
        )
        for z in model.zones
        if z.min_flow_fraction is not None and z.min_flow_fraction < ACTION_LOW and assignment.get(z.name)
    }

    def judge(kpis):
        return verdict(
            default_kpis, kpis, objective=objective, tolerance=tolerance, discomfort_abs_tol_kh=discomfort_abs_tol_kh
        )

    with_policy = [z for z, p in assignment.items() if p is not None]
    runs = 0
    reverted: dict[str, str] = {}
    candidates: list[tuple[str, dict[str, str | None], dict[str, float]]] = [
        ("selected", dict(assignment), selected_kpis)
    ]
    if with_policy:
        leave_one_out = {z: record.without(z) for z in with_policy}
        outputs = simulate_candidates(
            spec,
            start,
            days,
            assignments=leave_one_out,
            library=library,
            workers=workers,
            ray_address=ray_address,
            controllable=controllable,
        )
        runs += len(outputs)
        value_selected = objective.value(selected_kpis)
        for z in with_policy:
            value_without = objective.value(outputs[z].kpis)
            if value_without >= value_selected:
                gain = value_without - value_selected
                effect = f"saves {gain:.1f} {objective.unit}-equivalent" if gain > 0 else "changes nothing"
                reverted[z] = (
                    f"handing it back to the default controller {effect} of energy and comfort together (what it "
                    "runs does not help)"
                )
        kept = {z: (None if z in reverted else p) for z, p in assignment.items()}
        if reverted and any(p is not None for p in kept.values()):
            out = simulate_candidates(
                spec,
                start,
                days,
                assignments={"kept": Assignment(kept)},
                library=library,
                workers=workers,
                ray_address=ray_address,
                controllable=controllable,
            )["kept"]
            runs += 1
            candidates.append(("kept zones", kept, dict(out.kpis)))
    best = None
    for name, cand, kpis in candidates:
        v = judge(kpis)
        if v["improvement"] and (best is None or objective.energy(kpis) < objective.energy(best[2])):
            best = (name, cand, kpis, v)
    if best is None:
        none = {z: None for z in assignment}
        why = "the validated assignment is not better than the default controller"
        result = GuardResult(
            assignment=none,
            kpis=dict(default_kpis),
            verdict={**judge(default_kpis), "improvement": False, "summary": f"default controller kept: {why}"},
            reverted={z: reverted.get(z, why) for z in with_policy},
            notes=notes,
            choice="default",
            runs=runs,
        )
    else:
        name, cand, kpis, v = best
        gone = {z: reverted[z] for z in reverted if cand.get(z) is None}
        result = GuardResult(
            assignment=cand, kpis=dict(kpis), verdict=v, reverted=gone, notes=notes, choice=name, runs=runs
        )
    result.kpis["objective_energy"] = objective.energy(result.kpis)
    result.wall_s = time.perf_counter() - t0
    return result


def guard_of_converged_search(
    refined,
    default_kpis: dict[str, float],
    *,
    objective: str | Objective = DEFAULT_OBJECTIVE,
    tolerance: float = 0.05,
    discomfort_abs_tol_kh: float = 0.0,
) -> GuardResult:
    """The guard's decision on a refinement that converged (:class:`bsel.validation.refine.RefineResult`), with no
    extra run: its last sweep simulated every zone handed back to the default controller and none of those runs
    beat the assignment, which is the guard's leave-one-zone-out test. The verdict against the default decides
    between the refined assignment and the default controller everywhere."""
    if not refined.converged:
        raise ValueError("only a converged refinement has tested every zone against the default controller")
    objective = get_objective(objective)
    kpis = dict(refined.kpis)
    v = verdict(
        default_kpis, kpis, objective=objective, tolerance=tolerance, discomfort_abs_tol_kh=discomfort_abs_tol_kh
    )
    assignment = dict(refined.assignment)
    if not v["improvement"] or all(p is None for p in assignment.values()):
        why = "the refined assignment is not better than the default controller"
        v0 = verdict(
            default_kpis,
            default_kpis,
            objective=objective,
            tolerance=tolerance,
            discomfort_abs_tol_kh=discomfort_abs_tol_kh,
        )
        result = GuardResult(
            assignment={z: None for z in assignment},
            kpis=dict(default_kpis),
            verdict={**v0, "improvement": False, "summary": f"default controller kept: {why}"},
            reverted={z: why for z, p in assignment.items() if p is not None},
            choice="default",
        )
    else:
        result = GuardResult(assignment=assignment, kpis=kpis, verdict=v, choice="refined")
    result.kpis["objective_energy"] = objective.energy(result.kpis)
    return result


def guarded_assignment(report_path: str | Path, selection=None) -> Assignment:
    """The assignment a validation report (``bsel validate --out``) ships: its guarded assignment, or the
    validated pick when it ran without the guard (``None`` zones: the default controller).

    With ``selection`` (the :class:`bsel.selection.Selection` the report validated), the report must name the
    same zones. ``ValueError`` naming the file and the field when the report is not a ``bsel-validation/1``
    object or has no assignment.
    """
    path = Path(report_path)
    try:
        report = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable validation report ({exc})") from exc
    if not isinstance(report, dict) or report.get("format") != VALIDATION_FORMAT:
        found = report.get("format") if isinstance(report, dict) else type(report).__name__
        raise ValueError(f"{path}: field 'format' must be {VALIDATION_FORMAT!r} (bsel validate --out), got {found!r}")
    guarded = report.get("guarded") or {}
    chosen = guarded.get("assignment") if isinstance(guarded, dict) else None
    field_name = "guarded.assignment"
    if chosen is None:
        chosen, field_name = report.get("assignment"), "assignment"
    if not isinstance(chosen, dict) or not chosen:
        raise ValueError(f"{path}: field '{field_name}' must map zones to policy ids (or null)")
    if selection is not None:
        expected = set(selection.assignment())
        missing = sorted(expected - set(chosen))
        foreign = sorted(z for z, p in chosen.items() if p is not None and z not in expected)
        if missing or foreign:
            raise ValueError(
                f"{path}: field '{field_name}' "
                + (f"lacks the selection's zones {missing}" if missing else f"assigns the zones {foreign}")
                + " that the selection does not name: give the report of a validation of this selection"
            )
    return Assignment(chosen)
