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
import math
import statistics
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
    "auto_group_size",
    "coordinate_search",
    "move_groups",
    "per_zone_reference",
    "refine_in_model",
    "zone_candidates",
]

REFINE_FORMAT = "bsel-refinement/1"
#: The constant fractions a zone may take in the search (those above its floor).
REFINE_FRACTIONS: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.7)
#: Up to this many zones, every move is one zone's; above, the first sweeps move groups (:func:`auto_group_size`).
SINGLE_ZONE_MOVES_UP_TO = 30
#: a search run is stopped once it has taken this many times the median wall time of the runs of the same period
#: before it (a candidate that makes EnergyPlus's HVAC iterate without end): it counts as a run, is stored as
#: failed, and the search treats it as infeasible (never accepted)
RUN_WALL_FACTOR = 4.0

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
    screen : with a screening period: ``{days, kpis, default_kpis}`` of the search over it (``kpis`` is then the
        whole period's run of ``assignment``); ``None`` when the search ran over the whole period.
    timed_out : labels of the search's runs stopped by their wall-time limit (:data:`RUN_WALL_FACTOR`).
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
    screen: dict[str, Any] | None = None
    timed_out: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """The ``bsel-refinement/1`` object (JSON-ready)."""
        return {
            "format": REFINE_FORMAT,
            "assignment": dict(self.assignment),
            "kpis": dict(self.kpis),
            "start": self.start,
            "starts": {k: {f: _finite_or_none(x) for f, x in v.items()} for k, v in self.starts.items()},
            "moves": [dict(m) for m in self.moves],
            "runs": self.runs,
            "budget": self.budget,
            "sweeps": self.sweeps,
            "converged": self.converged,
            "discomfort_limit_kh": self.discomfort_limit_kh,
            "wall_s": self.wall_s,
            "screen": self.screen,
            "timed_out": list(self.timed_out),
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
                screen=data.get("screen"),
                timed_out=[str(x) for x in data.get("timed_out", [])],
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{REFINE_FORMAT}: missing or malformed field {exc}") from None


def _finite_or_none(x: Any) -> Any:
    """``None`` for an infinite or NaN float (a run stopped by its wall-time limit), else ``x`` (JSON has no inf)."""
    return None if isinstance(x, float) and not math.isfinite(x) else x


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


def _assignment_key(assignment: Mapping[str, str | None]) -> tuple:
    """A hashable key of an assignment (zones at the default controller left out: they are the same run)."""
    return tuple(sorted((z, c) for z, c in assignment.items() if c is not None))


def move_groups(visit: Sequence[str], size: int, loops: Mapping[str, str] | None = None) -> list[list[str]]:
    """The zones moved together in a sweep: ``visit`` (largest reheat first) cut into groups of at most ``size``
    zones of one air loop (``loops``: zone -> loop; zones on one loop share its supply air and fan), in the order
    of each group's first zone."""
    if size <= 1:
        return [[z] for z in visit]
    by_loop: dict[str, list[str]] = {}
    for z in visit:
        by_loop.setdefault((loops or {}).get(z, ""), []).append(z)
    groups = [zs[i : i + size] for zs in by_loop.values() for i in range(0, len(zs), size)]
    rank = {z: i for i, z in enumerate(visit)}
    return sorted(groups, key=lambda g: rank[g[0]])


def auto_group_size(n_zones: int) -> int:
    """Zones per move in the first sweep: one up to :data:`SINGLE_ZONE_MOVES_UP_TO` zones, else about a twelfth
    of the zones (halved each sweep down to one), so that a sweep costs a few dozen runs at any size."""
    return 1 if n_zones <= SINGLE_ZONE_MOVES_UP_TO else int(math.ceil(n_zones / 12))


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
    group_size: int | None = None,
    loops: Mapping[str, str] | None = None,
    progress: Callable[[int, int, str], None] | None = None,
    parallel: int = 1,
) -> RefineResult:
    """Coordinate search over per-zone candidates (see the module docstring).

    Parameters
    ----------
    zones : the zones that may move.
    candidates : zone -> its candidate ids (:func:`zone_candidates`).
    starts : label -> a start assignment; those in ``known`` are not simulated again.
    evaluate : simulates ``{label: Assignment}`` and returns ``{label: KPIs}`` (the objective's carriers,
        ``discomfort_kh``). An assignment already simulated in the search is never simulated again.
    default_kpis : the default controller's KPIs over the same period (the comfort reference).
    known : label -> KPIs of starts already simulated (the selection's pick and the default in a validation).
    max_runs : run budget, starts included; a descent stops before a batch would exceed it.
    max_sweeps : at most this many sweeps over the zones per descent.
    descents : descents start from this many starts that keep the limits: the lowest-energy start, then the start
        with the best objective value (energy plus the comfort weight times the discomfort,
        :meth:`bsel.objective.Objective.value`: comfort to trade for energy), further ones the next by energy.
        Every descent makes its first sweep (the budget shared equally); only the best one goes on (successive
        halving: the first sweep makes most of a descent's gain, the later ones little).
    floors : zone -> its constant floor (``None``: scheduled), for ``neighbourhood``.
    neighbourhood : a single-zone move tries the default, the zone's policies and the constants within this
        distance of the zone's current fraction (its floor for the default); ``None``: every candidate.
    order : the order zones are visited in (default: ``zones``).
    group_size : zones moved together in the first sweep (:func:`auto_group_size` by default), halved each sweep
        down to one; a group move takes every zone of the group one constant down, one up, or back to the default.
        Only a sweep of single-zone moves that moves nothing is convergence.
    loops : zone -> its air loop; a group holds zones of one loop (:func:`move_groups`).
    progress : ``progress(runs_done, max_runs, what)`` after every batch.
    parallel : simulations that run at once. A batch with fewer new runs is filled with the moves of the groups
        that follow, against the same current assignment (run ahead): they are used when the search reaches their
        group and the current assignment has not changed since, else they are spent runs. The search decides
        exactly as with ``parallel=1``; only its run count (and so where a budget stops it) can differ.
    """
    t0 = time.perf_counter()
    objective = get_objective(objective)
    limit = float(default_kpis["discomfort_kh"]) * (1.0 + tolerance) + discomfort_abs_tol_kh
    known = dict(known or {})
    floors = dict(floors or {})
    visit = list(order) if order is not None else list(zones)
    first_size = auto_group_size(len(zones)) if group_size is None else max(1, int(group_size))
    runs = 0
    cache: dict[tuple, dict[str, float]] = {}

    def energy(k: Mapping[str, float]) -> float:
        return objective.energy(k)

    def feasible(k: Mapping[str, float]) -> bool:
        return float(k["discomfort_kh"]) <= limit and ventilation_limit(default_kpis, k)[1]

    def simulate(batch: Mapping[str, Assignment]) -> dict[str, dict[str, float]]:
        """KPIs of every assignment of ``batch``, simulating only those the search has not run yet."""
        nonlocal runs
        out: dict[str, dict[str, float]] = {}
        todo: dict[str, Assignment] = {}
        for label, a in batch.items():
            key = _assignment_key(a.assignment())
            if key in cache:
                out[label] = cache[key]
            else:
                todo[label] = a
        if todo:
            for label, k in evaluate(todo).items():
                cache[_assignment_key(todo[label].assignment())] = out[label] = dict(k)
            runs += len(todo)
        return out

    def fraction_here(z: str, current: str | None) -> float | None:
        return fixed_fraction(current) if current is not None else floors.get(z)

    def near(z: str, current: str | None) -> list[str | None]:
        cands = list(candidates.get(z, [None]))
        here = fraction_here(z, current)
        if neighbourhood is None or here is None:  # a library policy or a scheduled default: no fraction to be near
            return cands
        return [c for c in cands if fixed_fraction(c) is None or abs(fixed_fraction(c) - here) <= neighbourhood + 1e-9]

    def shifted(z: str, current: str | None, direction: int) -> str | None:
        """The zone's next constant below (``-1``) or above (``+1``) its current fraction; below the lowest
        constant, the default controller (its floor); a library policy or a scheduled default stays."""
        here = fraction_here(z, current)
        if here is None:
            return current
        consts = sorted(f for c in candidates.get(z, ()) if (f := fixed_fraction(c)) is not None)
        if direction > 0:
            above = [f for f in consts if f > here + 1e-9]
            return fixed_id(above[0]) if above else current
        below = [f for f in consts if f < here - 1e-9]
        if below:
            return fixed_id(below[-1])
        return None if None in candidates.get(z, [None]) else current

    def group_moves(group: list[str], current: dict[str, str | None]) -> list[dict[str, str | None]]:
        if len(group) == 1:
            z = group[0]
            return [{z: c} for c in near(z, current.get(z)) if c != current.get(z)]
        moves = []
        for change in (
            {z: shifted(z, current.get(z), -1) for z in group},
            {z: shifted(z, current.get(z), +1) for z in group},
            {z: None for z in group},
        ):
            if any(change[z] != current.get(z) for z in group) and change not in moves:
                moves.append(change)
        return moves

    todo = {label: a for label, a in starts.items() if label not in known}
    for label, k in known.items():
        if label in starts:
            cache[_assignment_key(starts[label].assignment())] = dict(k)
    if todo:
        known.update(simulate(todo))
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
    by_value = sorted(ok, key=lambda x: -objective.value(known[x]))
    chosen = [ok[0]]
    for x in [*by_value, *ok]:
        if len(chosen) >= max(1, int(descents)):
            break
        if x not in chosen:
            chosen.append(x)

    @dataclass
    class Descent:
        start: str
        current: dict[str, str | None]
        kpis: dict[str, float]
        moves: list[dict[str, Any]] = field(default_factory=list)
        sweeps: int = 0
        size: int = first_size
        converged: bool = False
        exhausted: bool = False
        runs: int = 0

        def sweep(self, budget: int) -> None:
            """One sweep over the groups of the current size; ``budget``: runs this sweep may use."""
            self.sweeps += 1
            size, moved, used = self.size, False, 0
            groups = move_groups(visit, size, loops)

            def batch_of(group: list[str]) -> tuple[dict[str, Assignment], list[dict[str, str | None]]]:
                moves = group_moves(group, self.current)
                labels = (f"{self.start}: {'+'.join(group)}#{i}" for i in range(len(moves)))
                return {lb: Assignment({**self.current, **m}) for lb, m in zip(labels, moves, strict=True)}, moves

            for index, group in enumerate(groups):
                batch, moves = batch_of(group)
                if not moves:
                    continue
                new = sum(1 for a in batch.values() if _assignment_key(a.assignment()) not in cache)
                if used + new > budget:
                    self.exhausted = True
                    break
                ahead: dict[str, Assignment] = {}  # the next groups' moves, to fill the parallel runs
                seen = {_assignment_key(a.assignment()) for a in batch.values()}
                for later in groups[index + 1 :]:
                    if new + len(ahead) >= parallel:
                        break
                    for label, a in batch_of(later)[0].items():
                        key = _assignment_key(a.assignment())
                        room = new + len(ahead) < parallel and used + new + len(ahead) < budget
                        if key not in cache and key not in seen and room:
                            ahead[label] = a
                            seen.add(key)
                before = runs
                results = simulate({**batch, **ahead})
                used += runs - before
                self.runs += runs - before
                best_m, best_k = None, None
                for (label, _), m in zip(batch.items(), moves, strict=True):
                    k = results[label]
                    if feasible(k) and energy(k) < energy(self.kpis) and (best_k is None or energy(k) < energy(best_k)):
                        best_m, best_k = m, k
                if best_m is not None:
                    for z in group:
                        if best_m.get(z, self.current.get(z)) != self.current.get(z):
                            self.moves.append(
                                {
                                    "start": self.start,
                                    "sweep": self.sweeps,
                                    "zone": z,
                                    "zones_moved": len(group),
                                    "before": self.current.get(z),
                                    "after": best_m[z],
                                    "objective_energy": energy(best_k),
                                    "discomfort_kh": float(best_k["discomfort_kh"]),
                                }
                            )
                    self.current.update(best_m)
                    self.kpis = dict(best_k)
                    moved = True
                if progress is not None:
                    what = group[0] if len(group) == 1 else f"{len(group)} zones from {group[0]}"
                    progress(runs, max_runs, f"descent from {self.start}, sweep {self.sweeps}, {what}")
            self.size = max(1, size // 2)
            if not self.exhausted and not moved and size == 1:
                self.converged = True

        @property
        def done(self) -> bool:
            return self.converged or self.exhausted or self.sweeps >= max_sweeps

    def descent_of(label: str) -> Descent:
        current = dict(starts[label].assignment())
        for z in zones:
            current.setdefault(z, None)
        return Descent(label, current, dict(known[label]))

    if progress is not None:
        progress(runs, max_runs, f"starts simulated; descents from {', '.join(chosen)}")
    ends = [descent_of(label) for label in chosen]
    for i, d in enumerate(ends):  # every descent's first sweep, the budget left shared equally
        d.sweep(max(0, (max_runs - runs) // (len(ends) - i)))
    best = min(ends, key=lambda d: energy(d.kpis))
    while not best.done:  # only the best goes on
        best.sweep(max(0, max_runs - runs))
    for d in ends:
        start_table[d.start].update(
            {
                "descent_energy": energy(d.kpis),
                "descent_runs": d.runs,
                "descent_converged": d.converged,
                "descent_sweeps": d.sweeps,
            }
        )
    kpis = {**best.kpis, "objective_energy": energy(best.kpis)}
    return RefineResult(
        assignment=best.current,
        kpis=kpis,
        start=best.start,
        starts=start_table,
        moves=[m for d in ends for m in d.moves],
        runs=runs,
        budget=int(max_runs),
        sweeps=best.sweeps,
        converged=best.converged,
        discomfort_limit_kh=limit,
        wall_s=time.perf_counter() - t0,
    )


def model_floors(spec) -> dict[str, float | None]:
    """Zone -> the model's own constant minimum fraction (the ventilation floor the runner enforces), ``None``
    for a zone whose minimum is scheduled (its floor changes per step)."""
    return {z.name: z.min_flow_fraction for z in spec.load().zones}


def _simulator(
    spec, library, start, days, *, workers, ray_address, store, group_id, kind, timed_out: list[str] | None = None
) -> Evaluate:
    """The search's ``evaluate``: simulates a batch in parallel. With ``timed_out`` (a list it appends the labels
    to), a run is limited to :data:`RUN_WALL_FACTOR` times the median wall time of the runs before it (none on the
    first batch) and a run stopped by that limit gets infinite energy and discomfort (infeasible)."""
    from bsel.validation.candidates import simulate_candidates

    walls: list[float] = []
    template: dict[str, float] = {}

    def evaluate(batch: Mapping[str, Assignment]) -> dict[str, dict[str, float]]:
        limited = timed_out is not None and bool(walls)
        stopped: list[str] = []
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
            max_wall_s=RUN_WALL_FACTOR * statistics.median(walls) if limited else None,
            on_timeout=(lambda label, _exc: stopped.append(label)) if limited else None,
        )
        walls.extend(float(out.wall_s) for out in outputs.values())
        kpis = {label: dict(out.kpis) for label, out in outputs.items()}
        if kpis and not template:
            template.update(next(iter(kpis.values())))
        for label in stopped:
            kpis[label] = {k: math.inf for k in template}
            timed_out.append(label)
        return kpis

    return evaluate


def _session(workers: int | None, ray_address: str | None):
    """One Ray session for all of a search's batches (the rule of :func:`bsel.parallel.execute`:
    ``workers=0`` without an address runs in this process, without Ray)."""
    from bsel.parallel import ray_session

    if workers == 0 and ray_address is None:
        return contextlib.nullcontext()
    return ray_session(workers, ray_address)


def _parallel_slots(workers: int | None) -> int:
    """Simulations that run at once in the search's session: the CPUs of the Ray it runs on (a local one with
    ``workers`` CPUs, or a cluster), 1 in this process (``workers=0`` without Ray)."""
    try:
        import ray

        if ray.is_initialized():
            return max(1, int(ray.cluster_resources().get("CPU", 1)))
    except Exception:  # noqa: BLE001 - no Ray: one at a time
        pass
    return max(1, int(workers or 1))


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
    group_size: int | None = None,
    screen_days: int | None = None,
) -> RefineResult:
    """Refine an assignment by simulation in the building's model over ``start``/``days``.

    ``group_size``: zones moved together in the first sweep (:func:`auto_group_size` by default), within an air
    loop of the model. ``screen_days``: the search runs over the first ``screen_days`` days of the period (the
    default and the starts simulated again over them), and its end point is simulated once over the whole period:
    the result's KPIs are the whole period's, so the verdict and the guard judge the period asked for.

    ``selected`` (with its simulated ``selected_kpis``) is one start; the uniform fractions and the default are
    the others. ``policies``: zone -> extra library candidates (the selection's top-k). Everything else as in
    :func:`coordinate_search`; the runs go through one Ray session (``workers`` processes, or the cluster at
    ``ray_address``) and, with a ``store``, each is recorded (``kind``, ``group_id``). ``zones``: only these zones
    move (default: every VAV zone of the building; the others keep the default controller).
    """

    model = spec.load()
    building_zones = list(model.zone_names)
    zones = building_zones if zones is None else [z for z in building_zones if z in set(zones)]
    if not zones:
        raise ValueError("the refinement has no zone of this building to move")
    floors = model_floors(spec)
    loops = {z.name: z.air_loop for z in model.zones}
    candidates = zone_candidates(zones, floors, fractions=fractions, policies=policies)
    screening = screen_days is not None and 0 < int(screen_days) < int(days)
    search_days = int(screen_days) if screening else int(days)
    starts: dict[str, Assignment] = {"default": Assignment({z: None for z in zones})}
    known: dict[str, Mapping[str, float]] = {}
    if not screening:
        known["default"] = dict(default_kpis)
    if selected is not None:
        starts["selected"] = selected
        if selected_kpis is not None and not screening:
            known["selected"] = dict(selected_kpis)
    for f in fractions:  # the same constant in every zone, the default where the zone's floor is not below it
        starts[f"uniform {float(f):.2f}"] = Assignment(
            {z: fixed_id(f) if floors[z] is None or float(f) > floors[z] + 1e-9 else None for z in zones}
        )
    timed_out: list[str] = []
    evaluate = _simulator(
        spec,
        library,
        start,
        search_days,
        workers=workers,
        ray_address=ray_address,
        store=store,
        group_id=group_id,
        kind=kind,
        timed_out=timed_out,
    )
    extra = 0
    with _session(workers, ray_address):
        reference = dict(default_kpis)
        if screening:  # the comfort reference over the screening days
            reference = evaluate({"default": starts["default"]})["default"]
            known["default"] = reference
            extra += 1
        result = coordinate_search(
            zones,
            candidates,
            starts,
            evaluate,
            reference,
            known=known,
            objective=objective,
            tolerance=tolerance,
            discomfort_abs_tol_kh=discomfort_abs_tol_kh,
            max_runs=max(1, max_runs - 2 * int(screening)),
            max_sweeps=max_sweeps,
            descents=descents,
            floors=floors,
            neighbourhood=neighbourhood,
            order=_zone_order(default_zone_kpis, zones),
            group_size=group_size,
            loops=loops,
            progress=progress,
            parallel=_parallel_slots(workers),
        )
        if screening:  # the end point over the whole period
            if any(p is not None for p in result.assignment.values()):
                whole = _simulator(
                    spec,
                    library,
                    start,
                    int(days),
                    workers=workers,
                    ray_address=ray_address,
                    store=store,
                    group_id=group_id,
                    kind=kind,
                )({"refined": Assignment(result.assignment)})["refined"]
                extra += 1
            else:
                whole = dict(default_kpis)
            result.screen = {
                "days": search_days,
                "kpis": dict(result.kpis),
                "default_kpis": dict(reference),
            }
            result.kpis = {**whole, "objective_energy": get_objective(objective).energy(whole)}
    result.runs += extra
    result.budget = int(max_runs)
    result.timed_out = timed_out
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
