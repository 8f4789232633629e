"""One simulation as a task for :mod:`bsel.parallel` (ground truth, seasonality chains, the guard, benchmarks).

:class:`SimTask` is one simulation: building, period and a per-zone assignment of policies that travel with the
task as a plain stacked state dict (:meth:`bsel.policies.PolicyBank.to_state_dict`), never as a pickled library
from disk. :func:`simulate_task` runs one in the current process (a Ray worker runs many).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["SimTask", "TaskOutput", "simulate_task", "stack_policies"]


@dataclass(frozen=True)
class SimTask:
    """One simulation of a building under a per-zone assignment.

    Attributes
    ----------
    key : the caller's identifier of the task.
    spec : the :class:`bsel.buildings.BuildingSpec` (plain paths; pickles).
    start, days : the period.
    assignment : zone name -> index into ``policies``; zones not named run the default controller. ``None`` or
        empty: the default controller everywhere.
    policies : stacked state dict of the policies used (``PolicyBank.to_state_dict()`` of a small subset).
    policy_ids : ids of those policies.
    controllable, ventilation_floor : :class:`bsel.sim.PatchOptions` ``controllable`` and ``ventilation_floor``.
    keep_records : return the per-step records too (large: 96 rows per zone and day).
    meta : anything the driver wants back with the result.
    fixed_fraction : run this minimum fraction in every zone, every step (instead of an assignment).
    fixed : zone name -> a constant minimum fraction for that zone (zones of ``assignment`` excluded).
    max_wall_s : stop the run after this many seconds of wall time (:class:`bsel.sim.SimulationTimeout`).
    """

    key: str
    spec: Any
    start: str
    days: int
    assignment: Mapping[str, int] | None = None
    policies: Mapping[str, Any] | None = None
    policy_ids: tuple[str, ...] = ()
    controllable: bool = True
    ventilation_floor: bool = True
    keep_records: bool = False
    meta: Mapping[str, Any] = field(default_factory=dict)
    fixed_fraction: float | None = None
    fixed: Mapping[str, float] | None = None
    max_wall_s: float | None = None


@dataclass
class TaskOutput:
    """What a :class:`SimTask` returns: ``kpis`` (RunKPIs as a dict), ``zone_kpis`` (per zone, with the
    ``policy_id`` each zone ran, ``None`` for default), ``records`` (only with ``keep_records``), the
    simulation's ``wall_s`` and the worker's ``pid``."""

    key: str
    kpis: dict[str, float]
    zone_kpis: pd.DataFrame
    records: pd.DataFrame | None
    wall_s: float
    pid: int
    meta: Mapping[str, Any] = field(default_factory=dict)


def simulate_task(task: SimTask) -> TaskOutput:
    """Run one :class:`SimTask` in this process."""
    import torch

    from bsel.policies.bank import PolicyBank
    from bsel.selection.assignment import fixed_id
    from bsel.sim import PatchOptions, build_runner
    from bsel.validation.controllers import AssignmentController

    torch.set_num_threads(1)
    # a fresh patched copy per task (patching takes well under 0.1 s) in a folder removed when the task ends:
    # a runner is never garbage-collected (EnergyPlus keeps its callbacks), so a long-lived worker process would
    # otherwise collect one patched model per task in /tmp
    with tempfile.TemporaryDirectory(prefix="bsel-model-") as work_dir:
        options = PatchOptions(
            start=task.start,
            days=int(task.days),
            controllable=task.controllable,
            ventilation_floor=task.ventilation_floor,
        )
        runner = build_runner(task.spec, options, work_dir)
        zones = list(runner.zones)
        controller = None
        ids: dict[str, str | None] = {z: None for z in zones}
        if task.fixed_fraction is not None:
            fraction = float(task.fixed_fraction)

            def controller(states, info):
                return np.full(len(states), fraction)

        elif task.assignment or task.fixed:
            by_lower = {z.lower(): z for z in zones}

            def zone_name(zone):
                name = by_lower.get(str(zone).lower())
                if name is None:
                    raise KeyError(f"task {task.key}: zone {zone!r} is not a VAV zone of {task.spec.key}")
                return name

            local = {zone_name(z): int(i) for z, i in (task.assignment or {}).items()}
            constants = {zone_name(z): float(f) for z, f in (task.fixed or {}).items()}
            if local and task.policies is None:
                raise ValueError(f"task {task.key}: an assignment needs policies")
            bank = PolicyBank.from_state_dict(dict(task.policies), list(task.policy_ids) or None) if local else None
            controller = AssignmentController(bank, [local.get(z) for z in zones], [constants.get(z) for z in zones])
            ids.update({z: bank.ids[i] for z, i in local.items()})
            ids.update({z: fixed_id(f) for z, f in constants.items()})
        result = runner.run(controller, max_wall_s=task.max_wall_s)
    zk = result.zone_kpis.copy()
    zk["policy_id"] = zk["zone"].map(ids).astype(object)
    return TaskOutput(
        key=task.key,
        kpis=result.kpis.to_dict(),
        zone_kpis=zk,
        records=result.records if task.keep_records else None,
        wall_s=result.wall_s,
        pid=os.getpid(),
        meta=dict(task.meta),
    )


def stack_policies(bank, indices: Sequence[int]) -> tuple[dict[str, Any], tuple[str, ...]]:
    """The plain state dict and ids of ``bank``'s policies at ``indices`` (what a :class:`SimTask` carries)."""
    sub = bank.subset(np.asarray(list(indices), dtype=np.int64))
    return sub.to_state_dict(), tuple(sub.ids)
