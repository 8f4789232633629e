"""Simulating several candidate controls of one building and period side by side, in parallel.

A candidate is a per-zone :class:`~bsel.selection.Assignment` (``None``: the default controller) or one
fixed minimum fraction for every zone. Each runs as an independent EnergyPlus simulation (one per core, or as Ray
tasks on a cluster), so a guard's leave-one-zone-out runs or a baseline's grid of fractions cost about one run
per core.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from bsel.selection import Assignment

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
) -> list:
    """One :class:`~bsel.validation.sweeps.SimTask` per candidate (fixed fractions first), each carrying only the
    policies it runs. ``assignments``: label -> :class:`~bsel.selection.Assignment`; ``fractions``: label ->
    fraction."""
    from bsel.validation.sweeps import SimTask, stack_policies

    tasks = []
    for label, fraction in (fractions or {}).items():
        tasks.append(SimTask(key=str(label), spec=spec, start=start, days=int(days), fixed_fraction=float(fraction)))
    for label, record in (assignments or {}).items():
        assignment = record.assignment()
        ids = sorted({p for p in assignment.values() if p is not None})
        if not ids:
            tasks.append(SimTask(key=str(label), spec=spec, start=start, days=int(days), controllable=controllable))
            continue
        if library is None:
            raise ValueError("assignments with policies need the policy library")
        index_of = {pid: i for i, pid in enumerate(library.ids)}
        unknown = [p for p in ids if p not in index_of]
        if unknown:
            raise KeyError(f"policies not in the library: {', '.join(unknown)}")
        state, stacked = stack_policies(library.bank, [index_of[p] for p in ids])
        local = {z: stacked.index(p) for z, p in assignment.items() if p is not None}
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
            )
        )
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
    """
    from bsel.validation.sweeps import execute, simulate_task

    tasks = candidate_tasks(
        spec, start, days, assignments=assignments, fractions=fractions, library=library, controllable=controllable
    )
    outputs: dict[str, Any] = {}

    def done(task, out, _run_id):
        outputs[task.key] = out
        if on_done is not None:
            on_done(task.key, out)

    execute(
        simulate_task,
        tasks,
        workers=workers,
        ray_address=ray_address,
        on_done=done,
        progress=progress,
        desc=f"{spec.key} candidates",
    )
    return outputs
