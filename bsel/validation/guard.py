"""The guard: never hand out an assignment that its own validation shows worse than the building's controller.

After the default and the selected assignment have been simulated, the guard asks of every zone that runs a
policy whether that policy helps: it simulates the assignment with that zone handed back to the default controller
(in parallel). A zone whose removal does not worsen the objective value (weighted HVAC energy plus the comfort
weight times discomfort) is reverted. The assignment of the zones that remain is simulated once more. The guarded
assignment is the best of (selected, the one with the kept zones) that the verdict calls an improvement over the
default (energy saved, discomfort within tolerance), and the default controller in every zone when neither is.

Up to 30 zones with a policy every zone is tested alone (Z + 1 runs at most). Above, zones are handed back in
groups of one air loop first and only the groups that do not help are halved and tested again
(:func:`hand_back_search`), so the runs grow with the number of groups and of zones that do not help.

Zones whose own minimum fraction lies below the library's action range (0.1) cannot be reproduced by any
policy; they are listed, and keep a policy only when the runs above show it helps.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bsel.objective import DEFAULT_OBJECTIVE, Objective, get_objective
from bsel.selection import Assignment
from bsel.spaces import ACTION_LOW
from bsel.validation.candidates import simulate_candidates
from bsel.validation.refine import auto_group_size, move_groups
from bsel.validation.verdict import verdict

__all__ = ["GuardResult", "guard_assignment", "guard_of_converged_search", "guarded_assignment", "hand_back_search"]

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
    group_size: int | None = None,
    loops: dict[str, str] | None = None,
) -> GuardResult:
    """Hand back to the default controller every zone whose policy does not help (see the module docstring).

    ``group_size``: zones handed back together in the first round (:func:`bsel.validation.refine.auto_group_size`
    by default: one zone each up to 30 zones), on one air loop (``loops``: zone -> loop, default: the model's). A
    group whose hand-back helps is halved and its halves tested again, down to single zones; where neither half
    helps alone, the group goes back whole. So the runs grow with the groups and the zones that do not help, not
    with every zone."""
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
        size = auto_group_size(len(with_policy)) if group_size is None else max(1, int(group_size))
        loops = loops if loops is not None else {z.name: z.air_loop for z in model.zones}
        value_selected = objective.value(selected_kpis)

        def gains(groups: list[list[str]]) -> list[float]:
            nonlocal runs
            outputs = simulate_candidates(
                spec,
                start,
                days,
                assignments={"+".join(g): record.without(*g) for g in groups},
                library=library,
                workers=workers,
                ray_address=ray_address,
                controllable=controllable,
            )
            runs += len(outputs)
            return [objective.value(outputs["+".join(g)].kpis) - value_selected for g in groups]

        for z, (gain, together) in hand_back_search(move_groups(with_policy, size, loops), gains).items():
            effect = f"saves {gain:.1f} {objective.unit}-equivalent" if gain > 0 else "changes nothing"
            group = "" if together == 1 else f" with the {together} zones of its group"
            reverted[z] = (
                f"handing it back to the default controller{group} {effect} of energy and comfort together (what "
                "it runs does not help)"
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


def hand_back_search(
    groups: list[list[str]], gains: Callable[[list[list[str]]], list[float]]
) -> dict[str, tuple[float, int]]:
    """Group testing of hand-backs: which zones go back to the default controller.

    ``gains(groups)`` simulates the assignment with each group handed back (one run per group, in parallel) and
    returns the objective value gained by each hand-back (>= 0: the group's policies do not help). A group that
    does not help is halved and its halves tested; a half that does not help is halved again, down to single
    zones; where neither half helps alone, the group goes back whole. Returns zone -> (gain of the hand-back it
    went back with, zones handed back together)."""
    out: dict[str, tuple[float, int]] = {}
    first = gains(groups) if groups else []
    to_split: list[tuple[list[str], float]] = []
    for g, gain in zip(groups, first, strict=True):
        if gain < 0:
            continue
        if len(g) == 1:
            out[g[0]] = (gain, 1)
        else:
            to_split.append((g, gain))
    while to_split:
        halves = [h for g, _ in to_split for h in (g[: len(g) // 2], g[len(g) // 2 :])]
        by_half = dict(zip(map(tuple, halves), gains(halves), strict=True))
        following: list[tuple[list[str], float]] = []
        for g, gain in to_split:
            useful = [h for h in (g[: len(g) // 2], g[len(g) // 2 :]) if by_half[tuple(h)] >= 0]
            if not useful:
                out.update({z: (gain, len(g)) for z in g})
            for h in useful:
                if len(h) == 1:
                    out[h[0]] = (by_half[tuple(h)], 1)
                else:
                    following.append((h, by_half[tuple(h)]))
        to_split = following
    return out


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
