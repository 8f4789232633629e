"""Validation of a selection in EnergyPlus, next to the building's own controller (docs/METHOD.md 7 and 8).

:func:`validate` simulates the same patched model twice, under the default controller and under the selected
per-zone assignment, and reports the KPIs side by side with their relative change, per zone too, and a verdict:
a selection is an *improvement* only if it lowers the objective's HVAC energy (by default ``site``: every HVAC
end use in every carrier, plant included) without raising the
thermal discomfort by more than a tolerance (docs/METHOD.md 8; 5 % by default; an absolute allowance in K*h can be
added, 0 by default, so that with a default run free of discomfort any rise counts).

With a :class:`~bsel.store.ResultsStore` every run is recorded (kind ``'validation'``; controller ``'default'``
or ``'selected'``; one ``group_id`` tying them together): it is ``'running'`` while it simulates, ``'done'``
with its KPIs, per-zone results and time series once finished, ``'failed'`` if it raised; a run whose process
died stays ``'running'`` until :meth:`~bsel.store.ResultsStore.mark_stale_runs` (called by every listing) fails
it. A crashed run is never ``'done'``.

With ``rotate=True`` the selected side runs policy rotation (Algorithm 1, :mod:`bsel.validation.rotation`):
the period is cut into calendar months, the selection controls the first, and each later month is controlled by
a selection made from the previous month's simulated logs. Each month is one stored run (controller
``'rotation'``) in the same group.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bsel.objective import DEFAULT_OBJECTIVE, Objective, get_objective
from bsel.selection import Assignment, Selection, SelectionConfig
from bsel.selection.assignment import fixed_id
from bsel.sim import PatchOptions, SimulationResult, build_runner
from bsel.sim.kpis import CARRIER_KPIS, END_USE_KPIS
from bsel.validation.controllers import AssignmentController, resolve_assignment, resolve_fixed
from bsel.validation.guard import GuardResult, guard_assignment, guard_of_converged_search
from bsel.validation.records import result_to_store, zone_frame_from_kpis
from bsel.validation.refine import RefineResult, refine_in_model
from bsel.validation.rotation import calendar_periods, rotate_policies, sum_kpis
from bsel.validation.verdict import _finite, kpi_change, verdict

__all__ = [
    "ENERGY_KPIS",
    "COMFORT_KPIS",
    "ValidationReport",
    "kpi_change",
    "run_stored",
    "validate",
    "validate_many",
    "verdict",
]

#: KPIs reported side by side (all of RunKPIs but the bookkeeping ones).
ENERGY_KPIS = (
    "objective_energy",
    "total_kwh",
    *CARRIER_KPIS,
    "total_kwh_m2",
    "hvac_electricity_kwh_m2",
    "gas_kwh_m2",
    *END_USE_KPIS,
    "reheat_kwh",
)
COMFORT_KPIS = ("discomfort_kh", "discomfort_total_kh", "hours_outside_1k")
VENTILATION_KPIS = ("ventilation_short_h", "ventilation_worst_shortfall")
REPORTED_KPIS = ENERGY_KPIS + COMFORT_KPIS + VENTILATION_KPIS
ZONE_METRICS = ("reheat_kwh", "cooling_kwh", "discomfort_kh", "hours_outside_1k", "mean_action", "ventilation_short_h")


def _sum_zones(results: Sequence[SimulationResult]) -> pd.DataFrame:
    frames = [r.zone_kpis for r in results]
    if len(frames) == 1:
        return frames[0].copy()
    cat = pd.concat(frames, ignore_index=True)
    agg = cat.groupby("zone", sort=False).agg(
        reheat_kwh=("reheat_kwh", "sum"),
        cooling_kwh=("cooling_kwh", "sum"),
        discomfort_kh=("discomfort_kh", "sum"),
        hours_outside_1k=("hours_outside_1k", "sum"),
        mean_action=("mean_action", "mean"),
    )
    return agg.reset_index()


@dataclass
class ValidationReport:
    """Default controller versus the selected assignment over one period.

    Attributes
    ----------
    building : building key.
    start, days : the simulated period.
    assignment : zone -> policy id (``None``: the zone ran the default controller). With rotation, the first
        month's assignment; ``monthly_assignments`` holds all.
    default, selected : KPI dicts (kWh, kWh/m2, K*h, h) of the two runs (summed over months with rotation).
    change : relative change ``(selected - default) / |default|`` per KPI (``None`` for a zero default).
    difference : ``selected - default`` per KPI.
    verdict : see :func:`verdict`.
    zones : per zone: ``zone, policy_id`` and ``<metric>_default``, ``<metric>_selected``, ``<metric>_change``
        for reheat, cooling (the zone's air loop), discomfort, hours outside 1 K and the mean action.
    group_id : ties the stored runs together (also set without a store).
    run_ids : ``{"default": id, "selected": [ids]}`` of the stored runs (empty without a store).
    rotate : whether the selected side used policy rotation.
    monthly_assignments : with rotation, one ``{zone: policy_id}`` per simulated month.
    wall_s : wall-clock seconds of the whole validation.
    objective : the objective the verdict judged by (the KPI dicts carry its weighted energy as
        ``objective_energy``).
    guarded : what the guard decided (:class:`~bsel.validation.guard.GuardResult`), when it ran.
    refined : the refinement in the model (:class:`~bsel.validation.refine.RefineResult`), when it ran; the guard
        then checked its assignment.
    floors : zone -> the ventilation floor every action kept (the model's own constant minimum fraction; ``None``
        for a scheduled minimum, whose value of each step was the floor).
    """

    building: str
    start: str
    days: int
    assignment: dict[str, str | None]
    default: dict[str, float]
    selected: dict[str, float]
    change: dict[str, float | None]
    difference: dict[str, float | None]
    verdict: dict[str, Any]
    zones: pd.DataFrame
    group_id: str
    run_ids: dict[str, Any] = field(default_factory=dict)
    rotate: bool = False
    monthly_assignments: list[dict[str, str | None]] = field(default_factory=list)
    wall_s: float = 0.0
    objective: Objective = field(default_factory=get_objective)
    guarded: GuardResult | None = None
    refined: RefineResult | None = None
    floors: dict[str, float | None] = field(default_factory=dict)

    @property
    def deliverable_assignment(self) -> dict[str, str | None]:
        """What may be handed out: the guarded assignment when the guard ran, else the selected one."""
        return dict(self.guarded.assignment) if self.guarded is not None else dict(self.assignment)

    def to_dict(self) -> dict[str, Any]:
        """The ``bsel-validation/1`` object: ``{"default": {kpi: value}, "selected": {...}, "change": {...},
        "difference", "verdict", "zones": [{...}], "building", "start", "days", "assignment", "group_id",
        "run_ids", "rotate", "monthly_assignments", "wall_s"}`` (NaN written as ``None``)."""

        def clean(d: Mapping[str, Any]) -> dict[str, Any]:
            return {
                k: (_finite(v) if isinstance(v, float | int | np.floating) and not isinstance(v, bool) else v)
                for k, v in d.items()
            }

        zones = [clean(r) for r in self.zones.astype(object).where(self.zones.notna(), None).to_dict("records")]
        return {
            "format": "bsel-validation/1",
            "building": self.building,
            "start": self.start,
            "days": self.days,
            "default": clean({k: self.default[k] for k in REPORTED_KPIS if k in self.default}),
            "selected": clean({k: self.selected[k] for k in REPORTED_KPIS if k in self.selected}),
            "change": clean({k: self.change.get(k) for k in REPORTED_KPIS if k in self.change}),
            "difference": clean({k: self.difference.get(k) for k in REPORTED_KPIS if k in self.difference}),
            "verdict": clean(self.verdict),
            "assignment": dict(self.assignment),
            "zones": zones,
            "group_id": self.group_id,
            "run_ids": self.run_ids,
            "rotate": self.rotate,
            "monthly_assignments": self.monthly_assignments,
            "wall_s": self.wall_s,
            "objective": self.objective.to_dict(),
            "guarded": None
            if self.guarded is None
            else {
                **self.guarded.to_dict(),
                "kpis": clean({k: self.guarded.kpis[k] for k in REPORTED_KPIS if k in self.guarded.kpis}),
                "verdict": clean(self.guarded.verdict),
            },
            "refined": None
            if self.refined is None
            else {
                **self.refined.to_dict(),
                "kpis": clean({k: self.refined.kpis[k] for k in REPORTED_KPIS if k in self.refined.kpis}),
            },
            "floors": dict(self.floors),
        }

    def to_json(self, path: str | os.PathLike[str] | None = None, *, indent: int | None = 2) -> str:
        """:meth:`to_dict` as strict JSON text (like ``Selection.to_json``); also written to ``path`` if given."""
        text = json.dumps(self.to_dict(), indent=indent, allow_nan=False) + "\n"
        if path is not None:
            Path(path).write_text(text, encoding="utf-8")
        return text

    def summary_table(self) -> pd.DataFrame:
        """KPI rows ``kpi, default, selected, change`` for display."""
        rows = [
            {"kpi": k, "default": self.default.get(k), "selected": self.selected.get(k), "change": self.change.get(k)}
            for k in REPORTED_KPIS
        ]
        return pd.DataFrame(rows)


def _zone_comparison(default_zones: pd.DataFrame, selected_zones: pd.DataFrame, assignment: Mapping) -> pd.DataFrame:
    d = default_zones.set_index("zone")
    s = selected_zones.set_index("zone").reindex(d.index)
    out = pd.DataFrame({"zone": d.index, "policy_id": [assignment.get(z) for z in d.index]})
    for m in ZONE_METRICS:
        if m not in d or m not in s:
            continue
        dv, sv = d[m].to_numpy(float), s[m].to_numpy(float)
        out[f"{m}_default"] = dv
        out[f"{m}_selected"] = sv
        with np.errstate(divide="ignore", invalid="ignore"):
            out[f"{m}_change"] = np.where(dv != 0, (sv - dv) / np.abs(dv), np.nan)
    return out.reset_index(drop=True)


def run_stored(store, kind, building, controller, config, group_id, label, simulate, policy_ids, timeseries):
    """Simulate with the run life cycle in the store (or without a store); returns (result, run_id)."""
    if store is None:
        return simulate(), None
    run_id = store.start_run(kind, building, controller, config, label=label, group_id=group_id)
    try:
        result = simulate()
        result_to_store(store, run_id, result, policy_ids, timeseries=timeseries)
    except BaseException as exc:
        try:
            store.fail_run(run_id, f"{type(exc).__name__}: {exc}")
        except Exception:  # noqa: BLE001 - the original error matters more
            pass
        raise
    return result, run_id


def validate(
    spec,
    selection: Mapping[str, Any],
    library,
    start: str = "01-01",
    days: int = 31,
    store=None,
    rotate: bool = False,
    progress: Callable[[str, int, int], None] | None = None,
    *,
    tolerance: float = 0.05,
    discomfort_abs_tol_kh: float = 0.0,
    selection_config=None,
    select_fn=None,
    store_timeseries: bool = True,
    controllable: bool = True,
    label: str | None = None,
    objective: str | Objective = DEFAULT_OBJECTIVE,
    guard: bool = False,
    guard_workers: int | None = 2,
    ray_address: str | None = None,
    refine: bool = False,
    refine_budget: int = 300,
    refine_top_k: int = 1,
    refine_screen_days: int | None = None,
) -> ValidationReport:
    """Simulate the default controller and the selected assignment over one period and compare them.

    Parameters
    ----------
    spec : :class:`bsel.buildings.BuildingSpec` (``get_building(...)``).
    selection : a :class:`bsel.selection.Selection` (checked against ``spec`` and ``library``) or an
        :class:`bsel.selection.Assignment`; zones it does not name run the default controller.
    library : the :class:`~bsel.policies.PolicyLibrary` the selection was made from (policies are resolved by
        ``policy_id``).
    start, days : the period, ``"MM-DD"`` and number of days.
    store : a :class:`~bsel.store.ResultsStore`, or ``None`` to keep nothing.
    rotate : run policy rotation on the selected side (monthly re-selection from the simulated logs).
    progress : ``progress(phase, step, n_steps)`` with phase ``"default"``, ``"selected"`` or
        ``"rotation MM"``, about once per simulated day.
    tolerance, discomfort_abs_tol_kh : allowed rise of discomfort for the verdict (see :func:`verdict`).
    selection_config : the :class:`bsel.selection.SelectionConfig` used to re-select with ``rotate=True``
        (default: the selection's own, or the default options for an :class:`~bsel.selection.Assignment`).
    select_fn : with ``rotate=True``, an injected selection step ``(logs, zones) -> selection`` instead of
        :func:`bsel.selection.select` (see :func:`bsel.validation.rotation.rotate_policies`).
    store_timeseries : store the per-step time series of both runs.
    controllable : :class:`~bsel.sim.PatchOptions` ``controllable`` (the default keeps the whole action range
        effective; the default controller then actuates the model's own values).
    label : free text stored with the runs.
    objective : what the verdict judges by (:mod:`bsel.objective`; ``site`` by default).
    guard : run the guard (:mod:`bsel.validation.guard`): zones whose policy does not help go back to the
        default controller, and the report's ``guarded`` holds the assignment that may be handed out.
    guard_workers, ray_address : parallel simulations of the guard and the refinement (processes on this
        machine, or a Ray cluster).
    refine : refine the pick in the model before the guard (:mod:`bsel.validation.refine`): a coordinate search
        over each zone's candidates (the default controller, constant fractions above the zone's floor and the
        selection's ``refine_top_k`` best policies), started from the best of the pick, the uniform fractions and
        the default, within ``refine_budget`` runs, every run recorded in the store. The guard then checks the
        refined assignment (no extra run when the search converged: its last sweep tried the default in every
        zone). ``refine_screen_days``: the search runs over the first days of the period only and its end point
        over the whole period (:func:`bsel.validation.refine.refine_in_model`).

    Returns
    -------
    ValidationReport
    """
    t0 = time.perf_counter()
    objective = get_objective(objective)
    if not isinstance(selection, Selection | Assignment):
        raise TypeError(f"selection must be a Selection or an Assignment, got {type(selection).__name__}")
    made_by_selection = isinstance(selection, Selection)
    if made_by_selection:  # it must belong to this building and library
        selection.check_building(spec)
        selection.check_library(library)
    options = PatchOptions(start=start, days=int(days), controllable=controllable)
    options.period()  # validates start/days before anything is stored
    with tempfile.TemporaryDirectory(prefix="bsel-model-") as work_dir:
        runner = build_runner(spec, options, work_dir)
        zones = list(runner.zones)
        indices = resolve_assignment(library, selection, zones)
        constants = resolve_fixed(selection, zones)
        if rotate and any(f is not None for f in constants):
            raise ValueError("policy rotation re-selects library policies: it cannot run constant fractions")
        assignment = _assignment_ids(library, zones, indices, constants)
        group_id = f"val-{uuid.uuid4().hex[:12]}"
        building = spec.key
        config = {
            "building": building,
            "model": spec.model_path.name,
            "weather": spec.weather_path.name,
            "start": start,
            "days": int(days),
            "controllable": controllable,
            "rotate": rotate,
            "assignment": assignment,
            "library": str(getattr(library, "directory", "")),
            "selection_options": selection.config.to_dict() if made_by_selection else None,
            "objective": objective.to_dict(),
        }

        def cb(phase):
            return (lambda k, n: progress(phase, k, n)) if progress is not None else None

        default_result, default_id = run_stored(
            store,
            "validation",
            building,
            "default",
            config,
            group_id,
            label,
            lambda: runner.run(None, progress=cb("default")),
            {z: None for z in zones},
            store_timeseries,
        )
        monthly: list[dict[str, str | None]] = []
        if not rotate:
            controller = AssignmentController(library, indices, constants)
            selected_result, sel_id = run_stored(
                store,
                "validation",
                building,
                "selected",
                config,
                group_id,
                label,
                lambda: runner.run(controller, progress=cb("selected")),
                assignment,
                store_timeseries,
            )
            selected_results, selected_ids = [selected_result], [sel_id]
        else:
            periods = calendar_periods(start, int(days))
            rot = rotate_policies(
                spec,
                library,
                initial=indices,
                periods=periods,
                config=None if select_fn is not None else (selection_config or _selection_config(selection)),
                select_fn=select_fn,
                store=store,
                group_id=group_id,
                kind="validation",
                controller_name="rotation",
                store_timeseries=store_timeseries,
                controllable=controllable,
                progress=progress,
                label=label,
            )
            selected_results, selected_ids = rot.results, rot.run_ids
            monthly = rot.assignments
        default = default_result.kpis.to_dict()
        selected = sum_kpis([r.kpis.to_dict() for r in selected_results])
        for kpis in (default, selected):
            kpis["objective_energy"] = objective.energy(kpis)
        change, difference = kpi_change(default, selected)
        guarded = None
        refined = None
        if refine:
            if rotate:
                raise ValueError("the refinement improves one assignment: it cannot be combined with policy rotation")
            refined = refine_in_model(
                spec,
                library,
                start,
                int(days),
                default,
                selected=Assignment(assignment),
                selected_kpis=selected,
                policies=_top_policies(selection, refine_top_k),
                zones=_refined_zones(selection) if made_by_selection else None,
                default_zone_kpis=default_result.zone_kpis,
                objective=objective,
                tolerance=tolerance,
                discomfort_abs_tol_kh=discomfort_abs_tol_kh,
                max_runs=refine_budget,
                screen_days=refine_screen_days,
                workers=guard_workers,
                ray_address=ray_address,
                store=store,
                group_id=group_id,
                progress=(lambda r, b, _what: progress("refinement", r, b)) if progress is not None else None,
            )
        if guard:
            if rotate:
                raise ValueError("the guard validates one assignment: it cannot be combined with policy rotation")
            if progress is not None:
                progress("guard", 0, 1)
            judge = {"tolerance": tolerance, "discomfort_abs_tol_kh": discomfort_abs_tol_kh, "objective": objective}
            if refined is not None and refined.converged:
                guarded = guard_of_converged_search(refined, default, **judge)
            else:
                guarded = guard_assignment(
                    spec,
                    library,
                    Assignment(refined.assignment if refined is not None else assignment),
                    default,
                    refined.kpis if refined is not None else selected,
                    start,
                    int(days),
                    workers=guard_workers,
                    ray_address=ray_address,
                    controllable=controllable,
                    **judge,
                )
            if progress is not None:
                progress("guard", 1, 1)
        report = ValidationReport(
            building=building,
            start=start,
            days=int(days),
            assignment=assignment,
            default=default,
            selected=selected,
            change=change,
            difference=difference,
            verdict=verdict(
                default,
                selected,
                tolerance=tolerance,
                discomfort_abs_tol_kh=discomfort_abs_tol_kh,
                objective=objective,
            ),
            zones=_zone_comparison(default_result.zone_kpis, _sum_zones(selected_results), assignment),
            group_id=group_id,
            run_ids={"default": default_id, "selected": [r for r in selected_ids if r is not None]}
            if store is not None
            else {},
            rotate=rotate,
            monthly_assignments=monthly,
            wall_s=time.perf_counter() - t0,
            objective=objective,
            guarded=guarded,
            refined=refined,
            floors={z.name: z.min_flow_fraction for z in spec.load().zones},
        )
        return report


def _refined_zones(selection: Selection) -> list[str]:
    """The zones the refinement may move: the selection's, and the building's zones that its logs lack (named in
    ``model_only_zones``; the model alone can choose for them)."""
    zones = list(selection.zones)
    return zones + [z for z in getattr(selection, "model_only_zones", {}) or {} if z not in selection.zones]


def _assignment_ids(library, zones, indices, constants) -> dict[str, str | None]:
    """Zone -> assignment id (library id, ``"fixed:F"`` or ``None``) from resolved indices and constants."""
    ids = list(library.ids)
    return {
        z: fixed_id(f) if f is not None else (ids[i] if i is not None else None)
        for z, i, f in zip(zones, indices, constants, strict=True)
    }


def _top_policies(selection: Selection | Assignment, k: int) -> dict[str, list[str]]:
    """Zone -> the ids of a selection's ``k`` best-ranked policies (nothing for a plain assignment)."""
    if not isinstance(selection, Selection) or k <= 0:
        return {}
    return {z: [r.policy_id for r in zs.top_k[:k]] for z, zs in selection.zones.items()}


def _selection_config(selection: Selection | Assignment) -> SelectionConfig:
    """The options a rotation re-selects with: the selection's own, the defaults for a plain assignment."""
    return selection.config if isinstance(selection, Selection) else SelectionConfig()


def validate_many(
    spec,
    library,
    assignments: Mapping[str, Selection | Assignment],
    start: str = "01-01",
    days: int = 31,
    store=None,
    *,
    workers: int | None = 2,
    ray_address: str | None = None,
    tolerance: float = 0.05,
    discomfort_abs_tol_kh: float = 0.0,
    controllable: bool = True,
    progress: bool = True,
    label: str | None = None,
    objective: str | Objective = DEFAULT_OBJECTIVE,
) -> pd.DataFrame:
    """Several assignments and the default controller over one period, simulated in parallel (Ray).

    Parameters
    ----------
    assignments : label -> :class:`~bsel.selection.Selection` or :class:`~bsel.selection.Assignment`, e.g.
        ``{"GK-SNIP*": sel1, "Best GT": Assignment({...})}``.
    Other parameters as in :func:`validate` and :func:`bsel.experiments.ground_truth.ground_truth`.

    Returns
    -------
    DataFrame
        One row per label, ``"Default"`` first: ``label``, the KPIs of :data:`REPORTED_KPIS`,
        ``change_total_kwh``, ``change_discomfort_kh`` (relative to the default), ``improvement``,
        ``verdict`` (the reason), ``run_id``. All runs share one ``group_id`` (in ``attrs["group_id"]``).
    """
    from bsel.parallel import execute, fail_stored_run
    from bsel.validation.candidates import candidate_tasks
    from bsel.validation.sweeps import simulate_task

    zones = list(spec.load().zone_names)
    group_id = f"val-{uuid.uuid4().hex[:12]}"
    plain = {"Default": Assignment()}
    for name, sel in assignments.items():
        chosen = _assignment_ids(library, zones, resolve_assignment(library, sel, zones), resolve_fixed(sel, zones))
        plain[str(name)] = Assignment({z: p for z, p in chosen.items() if p is not None})
    tasks = candidate_tasks(spec, start, days, assignments=plain, library=library, controllable=controllable)
    outputs: dict[str, Any] = {}
    run_ids: dict[str, str | None] = {}

    def on_submit(task):
        if store is None:
            return None
        assignment = {z: (task.policy_ids[i] if task.assignment else None) for z, i in (task.assignment or {}).items()}
        config = {
            "building": spec.key,
            "start": start,
            "days": int(days),
            "assignment": assignment,
            "controllable": controllable,
            "label": task.key,
        }
        controller = "default" if task.key == "Default" else "selected"
        return store.start_run("validation", spec.key, controller, config, label=label or task.key, group_id=group_id)

    def on_done(task, out, run_id):
        outputs[task.key] = out
        run_ids[task.key] = run_id
        if store is not None:
            store.finish_run(run_id, out.kpis, zone_frame_from_kpis(out.zone_kpis), None)

    execute(
        simulate_task,
        tasks,
        workers=workers,
        ray_address=ray_address,
        on_submit=on_submit,
        on_done=on_done,
        on_error=fail_stored_run(store),
        progress=progress,
        desc=f"validation {spec.key}",
    )
    objective = get_objective(objective)
    default = {**outputs["Default"].kpis, "objective_energy": objective.energy(outputs["Default"].kpis)}
    rows = []
    for task in tasks:
        k = {**outputs[task.key].kpis, "objective_energy": objective.energy(outputs[task.key].kpis)}
        v = verdict(default, k, tolerance=tolerance, discomfort_abs_tol_kh=discomfort_abs_tol_kh, objective=objective)
        rel, _ = kpi_change(default, k)
        rows.append(
            {
                "label": task.key,
                **{c: k[c] for c in REPORTED_KPIS},
                "change_total_kwh": rel["total_kwh"],
                "change_discomfort_kh": rel["discomfort_kh"],
                "improvement": v["improvement"] if task.key != "Default" else None,
                "verdict": v["reason"] if task.key != "Default" else "",
                "run_id": run_ids.get(task.key),
            }
        )
    frame = pd.DataFrame(rows)
    frame.attrs["group_id"] = group_id
    return frame
