"""Refinement in the target model: a coordinate search over per-zone candidates, simulated in EnergyPlus.

Off-policy evaluation ranks a zone's policies by the zone's share of the building's energy, which is not the
zone's effect on the building (shared air-loop and plant energy move with every zone's minimum). When the
building's model is there, the selection is improved by simulation instead:

- **Candidates per zone**: the building's own controller (``None``), constant minimum fractions above the zone's
  floor (``"fixed:F"`` ids, :func:`bsel.selection.assignment.fixed_id`) and, for a selection, the zone's best
  ranked policies (its pick by default).
- **Starts**: the selection's pick, every uniform fraction of the grid (the same constant in every zone, the
  zone's own minimum where that is higher) and the default controller are simulated. Descents start from the
  lowest-energy start that keeps the limits and from the one with the best objective value (comfort to trade):
  a single descent from the default or the floors stops early where the zones' minima act together.
- **Moves**: zone after zone (largest reheat first), the zone's candidates near its current fraction are
  simulated at once, in parallel, with every other zone as it stands; the best is kept when it lowers the
  objective energy, keeps the mean discomfort within ``(1 + tolerance)`` times the default's (plus an absolute
  allowance) and leaves zones short of outdoor air for no more occupied zone-hours than the default does: the
  verdict's own rule. A descent stops when a sweep moves nothing (converged) or its share of the budget is
  spent; the better end point wins.
- At convergence the default controller was a candidate of every zone in the last sweep and did not win: the
  leave-one-zone-out check of the guard has been made (:func:`bsel.validation.guard.guard_of_converged_search`).

:func:`coordinate_search` is the search on plain records with an injected ``evaluate`` (tests use a fake
simulator); :func:`refine_in_model` runs it with EnergyPlus (:func:`~bsel.validation.candidates.simulate_candidates`,
processes or a Ray cluster, every run recorded in the store when one is given); :func:`per_zone_reference` is the
per-zone reference (constants only, ``bsel baseline --per-zone``).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from bsel.objective import DEFAULT_OBJECTIVE, Objective, get_objective
from bsel.selection import Assignment
from bsel.selection.assignment import fixed_fraction, fixed_id
from bsel.spaces import ACTION_LOW
from bsel.validation.verdict import ventilation_limit

__all__ = [
    "REFINE_FORMAT",
    "REFINE_FRACTIONS",
    "RefineResult",
    "coordinate_search",
    "per_zone_reference",
    "refine_in_model",
    "zone_candidates",
]

REFINE_FORMAT = "bsel-refinement/1"
#: The constant fractions a zone may take in the search (those above its floor).
REFINE_FRACTIONS: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.7)

#: ``evaluate({label: Assignment}) -> {label: KPI dict}``: simulate the candidates (in parallel).
Evaluate = Callable[[Mapping[str, Assignment]], Mapping[str, Mapping[str, float]]]


@dataclass
class RefineResult:
    """What the search found.

    Attributes
    ----------
    assignment : zone -> assignment id (library policy, ``"fixed:F"``, ``None`` for the default controller).
    kpis : KPIs of ``assignment`` (with ``objective_energy``).
    start : the label of the start the descent began from (``"selected"``, ``"uniform 0.30"``, ``"default"``).
    starts : label -> ``{objective_energy, discomfort_kh, feasible}`` of every start simulated.
    moves : accepted moves in order: ``{sweep, zone, before, after, objective_energy, discomfort_kh}``.
    runs : simulations used (starts included).
    budget : the run budget.
    sweeps : sweeps made.
    converged : the last sweep moved nothing (every zone's candidates, the default among them, were tried).
    discomfort_limit_kh : the comfort limit every accepted move kept.
    wall_s : wall-clock seconds.
    """

    assignment: dict[str, str | None]
    kpis: dict[str, float]
    start: str
    starts: dict[str, dict[str, Any]] = field(default_factory=dict)
    moves: list[dict[str, Any]] = field(default_factory=list)
    runs: int = 0
    budget: int = 0
    sweeps: int = 0
    converged: bool = False
    discomfort_limit_kh: float = 0.0
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """The ``bsel-refinement/1`` object (JSON-ready)."""
        return {
            "format": REFINE_FORMAT,
            "assignment": dict(self.assignment),
            "kpis": dict(self.kpis),
            "start": self.start,
            "starts": {k: dict(v) for k, v in self.starts.items()},
            "moves": [dict(m) for m in self.moves],
            "runs": self.runs,
            "budget": self.budget,
            "sweeps": self.sweeps,
            "converged": self.converged,
            "discomfort_limit_kh": self.discomfort_limit_kh,
            "wall_s": self.wall_s,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RefineResult:
        """Rebuild from :meth:`to_dict`; ``ValueError`` naming the field that is missing or malformed."""
        if data.get("format") != REFINE_FORMAT:
            raise ValueError(f"field 'format' must be {REFINE_FORMAT!r}, got {data.get('format')!r}")
        try:
            return cls(
                assignment=dict(data["assignment"]),
                kpis={k: float(v) for k, v in data["kpis"].items()},
                start=str(data["start"]),
                starts=dict(data.get("starts", {})),
                moves=list(data.get("moves", [])),
                runs=int(data["runs"]),
                budget=int(data.get("budget", 0)),
                sweeps=int(data.get("sweeps", 0)),
                converged=bool(data.get("converged", False)),
                discomfort_limit_kh=float(data.get("discomfort_limit_kh", 0.0)),
                wall_s=float(data.get("wall_s", 0.0)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{REFINE_FORMAT}: missing or malformed field {exc}") from None


def zone_candidates(
    zones: Sequence[str],
    floors: Mapping[str, float | None],
    *,
    fractions: Sequence[float] = REFINE_FRACTIONS,
    policies: Mapping[str, Sequence[str]] | None = None,
) -> dict[str, list[str | None]]:
    """Per zone: the default controller (``None``), the constants of ``fractions`` above the zone's floor
    (``floors[z]``: its constant minimum fraction; ``None`` for a scheduled one, which keeps every constant; the
    runner raises an action to the floor of its step anyway) and the zone's ``policies`` (e.g. its OPE top-k)."""
    out: dict[str, list[str | None]] = {}
    for z in zones:
        floor = floors.get(z)
        low = max(ACTION_LOW, float(floor)) if floor is not None else ACTION_LOW
        cands: list[str | None] = [None]
        cands += [fixed_id(f) for f in fractions if float(f) > low + 1e-9 or (floor is None and float(f) >= low)]
        for pid in (policies or {}).get(z, ()):
            if pid not in cands:
                cands.append(pid)
        out[z] = cands
    return out


def coordinate_search(
    zones: Sequence[str],
    candidates: Mapping[str, Sequence[str | None]],
    starts: Mapping[str, Assignment],
    evaluate: Evaluate,
    default_kpis: Mapping[str, float],
    *,
    known: Mapping[str, Mapping[str, float]] | None = None,
    objective: str | Objective = DEFAULT_OBJECTIVE,
    tolerance: float = 0.05,
    discomfort_abs_tol_kh: float = 0.0,
    max_runs: int = 300,
    max_sweeps: int = 3,
    descents: int = 2,
    floors: Mapping[str, float | None] | None = None,
    neighbourhood: float | None = 0.1,
    order: Sequence[str] | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> RefineResult:
    """Coordinate search over per-zone candidates (see the module docstring).

    Parameters
    ----------
    zones : the zones that may move.
    candidates : zone -> its candidate ids (:func:`zone_candidates`).
    starts : label -> a start assignment; those in ``known`` are not simulated again.
    evaluate : simulates ``{label: Assignment}`` and returns ``{label: KPIs}`` (the objective's carriers,
        ``discomfort_kh``).
    default_kpis : the default controller's KPIs over the same period (the comfort reference).
    known : label -> KPIs of starts already simulated (the selection's pick and the default in a validation).
    max_runs : run budget, starts included; a descent stops before a zone's batch would exceed it.
    max_sweeps : at most this many sweeps over the zones per descent.
    descents : descend from this many starts that keep comfort, one after the other, the budget left shared
        equally among the descents still to run; the best end point wins. The first is the lowest-energy start,
        the second the start with the best objective value (energy plus the comfort weight times the discomfort,
        :meth:`bsel.objective.Objective.value`: comfort to trade for energy), further ones the next by energy.
        Zones whose minima act together (a supply-air reset that follows the most demanding zone) are found from a
        uniform start, not by single moves from the default.
    floors : zone -> its constant floor (``None``: scheduled), for ``neighbourhood``.
    neighbourhood : a move tries the default, the zone's policies and the constants within this distance of the
        zone's current fraction (its floor for the default); ``None``: every candidate. Further values are
        reached over several sweeps.
    order : the order zones are visited in (default: ``zones``).
    progress : ``progress(runs_done, max_runs, what)`` after every batch.
    """
    t0 = time.perf_counter()
    objective = get_objective(objective)
    limit = float(default_kpis["discomfort_kh"]) * (1.0 + tolerance) + discomfort_abs_tol_kh
    known = dict(known or {})
    floors = dict(floors or {})
    runs = 0

    def energy(k: Mapping[str, float]) -> float:
        return objective.energy(k)

    def feasible(k: Mapping[str, float]) -> bool:
        return float(k["discomfort_kh"]) <= limit and ventilation_limit(default_kpis, k)[1]

    def near(z: str, current: str | None) -> list[str | None]:
        cands = list(candidates.get(z, [None]))
        if neighbourhood is None:
            return cands
        here = fixed_fraction(current) if current is not None else floors.get(z)
        if current is not None and here is None:  # a library policy: no fraction to be near
            return cands
        if here is None:  # the default of a scheduled minimum
            return cands
        return [c for c in cands if fixed_fraction(c) is None or abs(fixed_fraction(c) - here) <= neighbourhood + 1e-9]

    todo = {label: a for label, a in starts.items() if label not in known}
    if todo:
        known.update(evaluate(todo))
        runs += len(todo)
    start_table = {
        label: {"objective_energy": energy(k), "discomfort_kh": float(k["discomfort_kh"]), "feasible": feasible(k)}
        for label, k in known.items()
        if label in starts
    }
    ok = sorted(
        (label for label in starts if start_table[label]["feasible"]), key=lambda x: start_table[x]["objective_energy"]
    )
    if not ok:
        raise ValueError("no start keeps discomfort within the tolerance (the default controller always does)")
    visit = list(order) if order is not None else list(zones)
    # the lowest-energy start (it usually sits on the comfort limit), then the start with the best objective value
    # (energy plus the comfort weight times the discomfort: comfort to trade for energy), then the next by energy
    by_value = sorted(ok, key=lambda x: -objective.value(known[x]))
    chosen = [ok[0]]
    for x in [*by_value, *ok]:
        if len(chosen) >= max(1, int(descents)):
            break
        if x not in chosen:
            chosen.append(x)

    def descend(label: str, budget: int) -> dict[str, Any]:
        nonlocal runs
        current = dict(starts[label].assignment())
        for z in zones:
            current.setdefault(z, None)
        current_kpis = dict(known[label])
        moves: list[dict[str, Any]] = []
        sweeps, converged, used = 0, False, 0
        while sweeps < max_sweeps:
            sweeps += 1
            moved, exhausted = False, False
            for z in visit:
                others = [c for c in near(z, current.get(z)) if c != current.get(z)]
                if not others:
                    continue
                if used + len(others) > budget:
                    exhausted = True
                    break
                batch = {f"{label}: {z}={c}": Assignment({**current, z: c}) for c in others}
                results = evaluate(batch)
                used += len(batch)
                runs += len(batch)
                best_c, best_k = None, None
                for c in others:
                    k = results[f"{label}: {z}={c}"]
                    if (
                        feasible(k)
                        and energy(k) < energy(current_kpis)
                        and (best_k is None or energy(k) < energy(best_k))
                    ):
                        best_c, best_k = c, k
                if best_k is not None:
                    moves.append(
                        {
                            "start": label,
                            "sweep": sweeps,
                            "zone": z,
                            "before": current.get(z),
                            "after": best_c,
                            "objective_energy": energy(best_k),
                            "discomfort_kh": float(best_k["discomfort_kh"]),
                        }
                    )
                    current[z] = best_c
                    current_kpis = dict(best_k)
                    moved = True
                if progress is not None:
                    progress(runs, max_runs, f"descent from {label}, sweep {sweeps}, zone {z}")
            if exhausted:
                break
            if not moved:
                converged = True
                break
        return {
            "start": label,
            "assignment": current,
            "kpis": current_kpis,
            "moves": moves,
            "sweeps": sweeps,
            "converged": converged,
            "runs": used,
        }

    if progress is not None:
        progress(runs, max_runs, f"starts simulated; descents from {', '.join(chosen)}")
    ends = []
    for i, label in enumerate(chosen):
        share = (max_runs - runs) // (len(chosen) - i)
        ends.append(descend(label, max(0, share)))
    best = min(ends, key=lambda e: energy(e["kpis"]))
    for e in ends:
        start_table[e["start"]].update(
            {"descent_energy": energy(e["kpis"]), "descent_runs": e["runs"], "descent_converged": e["converged"]}
        )
    kpis = {**best["kpis"], "objective_energy": energy(best["kpis"])}
    return RefineResult(
        assignment=best["assignment"],
        kpis=kpis,
        start=best["start"],
        starts=start_table,
        moves=[m for e in ends for m in e["moves"]],
        runs=runs,
        budget=int(max_runs),
        sweeps=best["sweeps"],
        converged=best["converged"],
        discomfort_limit_kh=limit,
        wall_s=time.perf_counter() - t0,
    )


def model_floors(spec) -> dict[str, float | None]:
    """Zone -> the model's own constant minimum fraction (the ventilation floor the runner enforces), ``None``
    for a zone whose minimum is scheduled (its floor changes per step)."""
    return {z.name: z.min_flow_fraction for z in spec.load().zones}


def _simulator(spec, library, start, days, *, workers, ray_address, store, group_id, kind) -> Evaluate:
    from bsel.validation.candidates import simulate_candidates

    def evaluate(batch: Mapping[str, Assignment]) -> dict[str, dict[str, float]]:
        outputs = simulate_candidates(
            spec,
            start,
            days,
            assignments=dict(batch),
            library=library,
            workers=workers,
            ray_address=ray_address,
            store=store,
            group_id=group_id,
            kind=kind,
        )
        return {label: dict(out.kpis) for label, out in outputs.items()}

    return evaluate


def _session(workers: int | None, ray_address: str | None):
    """One Ray session for all of a search's batches (the rule of :func:`bsel.parallel.execute`:
    ``workers=0`` without an address runs in this process, without Ray)."""
    from bsel.parallel import ray_session

    if workers == 0 and ray_address is None:
        return contextlib.nullcontext()
    return ray_session(workers, ray_address)


def _zone_order(zone_kpis, zones: Sequence[str]) -> list[str]:
    """Zones by the default run's reheat, largest first (where the most energy is), then the rest."""
    if zone_kpis is None or "reheat_kwh" not in getattr(zone_kpis, "columns", ()):
        return list(zones)
    by = dict(zip(zone_kpis["zone"], zone_kpis["reheat_kwh"], strict=False))
    return sorted(zones, key=lambda z: -float(by.get(z, 0.0)))


def refine_in_model(
    spec,
    library,
    start: str,
    days: int,
    default_kpis: Mapping[str, float],
    *,
    selected: Assignment | None = None,
    selected_kpis: Mapping[str, float] | None = None,
    policies: Mapping[str, Sequence[str]] | None = None,
    fractions: Sequence[float] = REFINE_FRACTIONS,
    default_zone_kpis=None,
    objective: str | Objective = DEFAULT_OBJECTIVE,
    tolerance: float = 0.05,
    discomfort_abs_tol_kh: float = 0.0,
    max_runs: int = 300,
    max_sweeps: int = 3,
    descents: int = 2,
    neighbourhood: float | None = 0.1,
    workers: int | None = 2,
    ray_address: str | None = None,
    store=None,
    group_id: str | None = None,
    kind: str = "refinement",
    progress: Callable[[int, int, str], None] | None = None,
    zones: Sequence[str] | None = None,
) -> RefineResult:
    """Refine an assignment by simulation in the building's model over ``start``/``days``.

    ``selected`` (with its simulated ``selected_kpis``) is one start; the uniform fractions and the default are
    the others. ``policies``: zone -> extra library candidates (the selection's top-k). Everything else as in
    :func:`coordinate_search`; the runs go through one Ray session (``workers`` processes, or the cluster at
    ``ray_address``) and, with a ``store``, each is recorded (``kind``, ``group_id``). ``zones``: only these zones
    move (default: every VAV zone of the building; the others keep the default controller).
    """

    building_zones = list(spec.load().zone_names)
    zones = building_zones if zones is None else [z for z in building_zones if z in set(zones)]
    if not zones:
        raise ValueError("the refinement has no zone of this building to move")
    floors = model_floors(spec)
    candidates = zone_candidates(zones, floors, fractions=fractions, policies=policies)
    starts: dict[str, Assignment] = {"default": Assignment({z: None for z in zones})}
    known: dict[str, Mapping[str, float]] = {"default": dict(default_kpis)}
    if selected is not None:
        starts["selected"] = selected
        if selected_kpis is not None:
            known["selected"] = dict(selected_kpis)
    for f in fractions:  # the same constant in every zone, the default where the zone's floor is not below it
        starts[f"uniform {float(f):.2f}"] = Assignment(
            {z: fixed_id(f) if floors[z] is None or float(f) > floors[z] + 1e-9 else None for z in zones}
        )
    evaluate = _simulator(
        spec, library, start, days, workers=workers, ray_address=ray_address, store=store, group_id=group_id, kind=kind
    )
    with _session(workers, ray_address):
        result = coordinate_search(
            zones,
            candidates,
            starts,
            evaluate,
            default_kpis,
            known=known,
            objective=objective,
            tolerance=tolerance,
            discomfort_abs_tol_kh=discomfort_abs_tol_kh,
            max_runs=max_runs,
            max_sweeps=max_sweeps,
            descents=descents,
            floors=floors,
            neighbourhood=neighbourhood,
            order=_zone_order(default_zone_kpis, zones),
            progress=progress,
        )
    # every zone of the building, those that did not move with the building's own controller
    result.assignment = {z: result.assignment.get(z) for z in building_zones}
    return result


def per_zone_reference(
    spec,
    start: str = "01-01",
    days: int = 31,
    *,
    objective: str | Objective = DEFAULT_OBJECTIVE,
    fractions: Sequence[float] = REFINE_FRACTIONS,
    tolerance: float = 0.05,
    discomfort_abs_tol_kh: float = 0.0,
    max_runs: int = 300,
    max_sweeps: int = 3,
    workers: int | None = 2,
    ray_address: str | None = None,
    store=None,
    progress: Callable[[int, int, str], None] | None = None,
) -> tuple[RefineResult, dict[str, float]]:
    """The per-zone reference: the best per-zone constant fractions (above each zone's floor) the coordinate
    search finds, with no library policy. Returns the result and the default controller's KPIs."""
    from bsel.validation.candidates import simulate_candidates

    with _session(workers, ray_address):
        out = simulate_candidates(
            spec, start, days, assignments={"default": Assignment()}, workers=workers, ray_address=ray_address
        )["default"]
        default = dict(out.kpis)
        result = refine_in_model(
            spec,
            None,
            start,
            days,
            default,
            fractions=fractions,
            default_zone_kpis=out.zone_kpis,
            objective=objective,
            tolerance=tolerance,
            discomfort_abs_tol_kh=discomfort_abs_tol_kh,
            max_runs=max(1, max_runs - 1),
            max_sweeps=max_sweeps,
            workers=workers,
            ray_address=ray_address,
            store=store,
            kind="reference",
            progress=progress,
        )
    result.runs += 1
    result.budget += 1
    default["objective_energy"] = get_objective(objective).energy(default)
    return result, default
