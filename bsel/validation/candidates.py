"""Simulating several candidate controls of one building and period side by side, in parallel.

A candidate is a per-zone :class:`~bsel.selection.Assignment` (``None``: the default controller) or one
fixed minimum fraction for every zone. Each runs as an independent EnergyPlus simulation (one per core, or as Ray
tasks on a cluster), so a guard's leave-one-zone-out runs or a baseline's grid of fractions cost about one run
per core.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

from bsel.selection import Assignment
from bsel.selection.assignment import is_library_id

__all__ = ["candidate_tasks", "simulate_candidates"]


def candidate_tasks(
    spec,
    start: str,
    days: int,
    *,
    assignments: Mapping[str, Assignment] | None = None,
    fractions: Mapping[str, float] | None = None,
    library=None,
    controllable: bool = True,
    max_wall_s: float | None = None,
) -> list:
    """One :class:`~bsel.validation.sweeps.SimTask` per candidate (fixed fractions first), each carrying only the
    policies it runs. ``assignments``: label -> :class:`~bsel.selection.Assignment`; ``fractions``: label ->
    fraction. ``max_wall_s``: each task's wall-time limit (:class:`~bsel.sim.SimulationTimeout` past it)."""
    from bsel.validation.sweeps import SimTask, stack_policies

    tasks = []
    for label, fraction in (fractions or {}).items():
        tasks.append(SimTask(key=str(label), spec=spec, start=start, days=int(days), fixed_fraction=float(fraction)))
    for label, record in (assignments or {}).items():
        record = record if isinstance(record, Assignment) else Assignment(record.assignment())
        assignment = record.assignment()
        fixed = record.fixed() or None
        ids = record.library_ids()
        if not ids:
            tasks.append(
                SimTask(key=str(label), spec=spec, start=start, days=int(days), controllable=controllable, fixed=fixed)
            )
            continue
        if library is None:
            raise ValueError("assignments with policies need the policy library")
        index_of = {pid: i for i, pid in enumerate(library.ids)}
        unknown = [p for p in ids if p not in index_of]
        if unknown:
            raise KeyError(f"policies not in the library: {', '.join(unknown)}")
        state, stacked = stack_policies(library.bank, [index_of[p] for p in ids])
        local = {z: stacked.index(p) for z, p in assignment.items() if is_library_id(p)}
        tasks.append(
            SimTask(
                key=str(label),
                spec=spec,
                start=start,
                days=int(days),
                assignment=local,
                policies=state,
                policy_ids=stacked,
                controllable=controllable,
                fixed=fixed,
            )
        )
    if max_wall_s is not None:
        tasks = [dataclasses.replace(t, max_wall_s=float(max_wall_s)) for t in tasks]
    return tasks


def simulate_candidates(
    spec,
    start: str,
    days: int,
    *,
    assignments: Mapping[str, Assignment] | None = None,
    fractions: Mapping[str, float] | None = None,
    library=None,
    workers: int | None = 2,
    ray_address: str | None = None,
    controllable: bool = True,
    progress: bool = False,
    on_done: Callable[[str, Any], None] | None = None,
    store=None,
    group_id: str | None = None,
    kind: str = "candidate",
    max_wall_s: float | None = None,
    on_timeout: Callable[[str, Exception], None] | None = None,
) -> dict[str, Any]:
    """Simulate every candidate; returns ``{label: TaskOutput}`` (KPIs as a dict, per-zone KPIs).

    Parameters
    ----------
    spec : the :class:`bsel.buildings.BuildingSpec`.
    start, days : the period (``MM-DD``, days).
    assignments : label -> :class:`~bsel.selection.Assignment` (needs ``library``).
    fractions : label -> a minimum fraction in [0.1, 1] applied in every zone, every step.
    library : the :class:`~bsel.policies.PolicyLibrary` the policy ids belong to.
    workers : parallel simulations (``0``: in this process, one after the other).
    store, group_id, kind : with a :class:`~bsel.store.ResultsStore`, every run is recorded there (``'running'``
        while it simulates, ``'done'`` with its KPIs and per-zone results, ``'failed'`` with the error), named by
        building, period and candidate label.
    max_wall_s, on_timeout : each run's wall-time limit; a run stopped by it is stored as failed and reported as
        ``on_timeout(label, error)`` (it is absent from the result); without ``on_timeout`` it fails the call like
        any other error.
    """
    from bsel.parallel import SweepError, execute, fail_stored_run
    from bsel.sim import SimulationTimeout
    from bsel.validation.records import zone_frame_from_kpis
    from bsel.validation.sweeps import simulate_task

    tasks = candidate_tasks(
        spec, start, days, assignments=assignments, fractions=fractions, library=library,
        controllable=controllable, max_wall_s=max_wall_s,
    )  # fmt: skip
    outputs: dict[str, Any] = {}

    labels = {str(k): a.assignment() for k, a in (assignments or {}).items()}

    def submit(task):
        if store is None:
            return None
        config = {
            "building": spec.key,
            "start": start,
            "days": int(days),
            "candidate": task.key,
            "fixed_fraction": task.fixed_fraction,
            "assignment": labels.get(task.key),
            "controllable": controllable,
        }
        label = f"{spec.key} {start} +{int(days)} d: {task.key}"
        return store.start_run(kind, spec.key, "candidate", config, label=label, group_id=group_id)

    def done(task, out, run_id):
        outputs[task.key] = out
        if store is not None and run_id is not None:
            store.finish_run(run_id, out.kpis, zone_frame_from_kpis(out.zone_kpis), None)
        if on_done is not None:
            on_done(task.key, out)

    results = execute(
        simulate_task,
        tasks,
        workers=workers,
        ray_address=ray_address,
        on_submit=submit,
        on_done=done,
        on_error=fail_stored_run(store),
        progress=progress,
        desc=f"{spec.key} candidates",
        raise_errors=on_timeout is None,
    )
    failures = [(task, out) for task, out in results if isinstance(out, BaseException)]
    others = [(task, exc) for task, exc in failures if not isinstance(exc, SimulationTimeout)]
    if others:
        first = others[0][1]
        raise SweepError(
            f"{len(others)} of {len(tasks)} task(s) failed; first: {type(first).__name__}: {first}", others
        )
    for task, exc in failures:
        on_timeout(task.key, exc)
    return outputs
