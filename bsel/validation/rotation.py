"""Policy rotation (thesis Algorithm 1, METHOD.md 7): re-select every month from the month just simulated.

Select from the given logs; then for each period (a calendar month, or a shorter slice of one under a budget)
simulate the current per-zone assignment, turn that period's simulated records (they are in the log format)
into logs and select the assignment of the next period from them. ``reward="heating+cooling"`` gives the
thesis's *NewReward* selection (reward 3.2); rotation with it is *PolicyRotation+NewReward*.

The selection step is pluggable: by default :func:`bsel.selection.select` with a
:class:`bsel.selection.SelectionConfig`; a ``select_fn(logs, zones) -> Selection | Assignment`` can be injected
(tests), and a ``pick`` can deploy something else than each zone's top-1 (an oracle that picks the truly best of
the selection's top-k, :func:`oracle_pick`).
"""

from __future__ import annotations

import calendar
import dataclasses
import datetime as dt
import tempfile
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from bsel.logs.generate import records_to_log_frame
from bsel.logs.loader import LogTable
from bsel.logs.schema import SIM_YEAR
from bsel.selection import Assignment, Selection
from bsel.sim import PatchOptions, SimulationResult, build_runner
from bsel.validation.controllers import AssignmentController, resolve_assignment
from bsel.validation.records import result_to_store

__all__ = [
    "RotationResult",
    "calendar_periods",
    "first_day_of",
    "make_selector",
    "month_periods",
    "oracle_pick",
    "records_to_logs",
    "rotate_policies",
    "sum_kpis",
]

#: ``select_fn(logs, zones) -> Selection | Assignment``: the selection step.
Selector = Callable[[LogTable, Sequence[str]], Selection | Assignment]
#: ``pick(selection, period_index) -> Assignment``: the assignment deployed from a selection.
Picker = Callable[..., Assignment]


def first_day_of(month: int, first_day: int | str = 1) -> int:
    """Day of the month a period starts on: ``first_day`` itself, or for ``"monday"`` the month's first Monday
    (a short budgeted period that starts on a weekend would see the air loops off most of the time)."""
    if isinstance(first_day, str):
        if first_day.lower() != "monday":
            raise ValueError(f"first_day must be a day number or 'monday', got {first_day!r}")
        return 1 + (7 - dt.date(SIM_YEAR, int(month), 1).weekday()) % 7
    return int(first_day)


def month_periods(
    months: Sequence[int] = tuple(range(1, 13)), days_per_month: int | None = None, first_day: int | str = 1
) -> list[tuple[str, int]]:
    """``[("MM-DD", days)]`` for the given months: the whole month, or ``days_per_month`` days from
    ``first_day`` (a day number, or ``"monday"`` for the month's first Monday): a budget where the first days
    of each month stand in for the month."""
    out = []
    for m in months:
        if not 1 <= int(m) <= 12:
            raise ValueError(f"month {m} is not 1..12")
        n = calendar.monthrange(SIM_YEAR, int(m))[1]
        day = first_day_of(int(m), first_day)
        days = n - day + 1 if days_per_month is None else min(int(days_per_month), n - day + 1)
        if days < 1:
            raise ValueError(f"month {m}: no days from day {day}")
        out.append((f"{int(m):02d}-{day:02d}", days))
    return out


def calendar_periods(start: str, days: int) -> list[tuple[str, int]]:
    """Cut ``[start, start + days)`` at month boundaries: ``[("MM-DD", days), ...]``."""
    first, last = PatchOptions(start=start, days=int(days)).period()
    out, day = [], first
    while day <= last:
        month_end = dt.date(day.year, day.month, calendar.monthrange(day.year, day.month)[1])
        end = min(month_end, last)
        out.append((f"{day.month:02d}-{day.day:02d}", (end - day).days + 1))
        day = end + dt.timedelta(days=1)
    return out


def records_to_logs(records: pd.DataFrame, source: str = "<simulated>") -> LogTable:
    """A simulated run's records as validated logs (what the next selection reads)."""
    return LogTable.from_frame(records_to_log_frame(records), source=source)


def sum_kpis(kpis: Sequence[Mapping[str, float]]) -> dict[str, float]:
    """KPIs of consecutive runs: energies, discomfort (mean over zones, summed over periods) and hours add up;
    the per-m2 figures are recomputed from the sums."""
    if not kpis:
        return {}
    out = {k: float(sum(float(d[k]) for d in kpis)) for k in kpis[0]}
    area = float(kpis[0].get("floor_area_m2", 0.0))
    out["floor_area_m2"] = area
    for k in ("hvac_electricity_kwh", "gas_kwh", "total_kwh"):
        if k in out:
            out[f"{k}_m2"] = out[k] / max(area, 1e-9)
    return out


def _config_with_reward(config, reward: str | None):
    if reward is None or config is None:
        return config
    names = {f.name for f in dataclasses.fields(config)}
    if "reward" not in names:
        raise TypeError(f"{type(config).__name__} has no 'reward' field")
    return dataclasses.replace(config, reward=reward)


def make_selector(library, config=None, reward: str | None = None) -> Selector:
    """The default selection step: :func:`bsel.selection.select` with ``config`` (reward overridden by
    ``reward`` when given); returns the :class:`~bsel.selection.Selection`."""
    from bsel.selection import SelectionConfig, select

    cfg = _config_with_reward(config if config is not None else SelectionConfig(), reward)

    def selector(logs: LogTable, zones: Sequence[str]) -> Selection:
        wanted = [z for z in zones if z in set(logs.zones)]
        return select(library, logs, cfg, zones=wanted)

    return selector


def oracle_pick(truth: pd.DataFrame | Sequence[pd.DataFrame], k: int = 5) -> Picker:
    """An oracle over a selection's top-k (thesis 5.1): per zone, the policy of the top-k with the best true
    value in ``truth`` (columns ``policy_id, zone, value``). Zones whose top-k has no true value keep the
    top-1. Needs ground truth, so it is a bound, not something deployable.

    ``truth`` may be one frame (used for every period) or one frame per period (the rotation oracle of the
    thesis judges each month's pick by that month's ground truth).
    """
    frames = [truth] if isinstance(truth, pd.DataFrame) else list(truth)
    tables = [{(r.zone, r.policy_id): float(r.value) for r in f.itertuples(index=False)} for f in frames]

    def pick(selection: Selection, period: int | None = None) -> Assignment:
        out = {}
        for zone, entry in selection.zones.items():
            values = tables[0] if len(tables) == 1 or period is None else tables[min(period, len(tables) - 1)]
            cands = [t.policy_id for t in entry.top_k[:k]] or [entry.policy_id]
            known = [(values[(zone, p)], -i, p) for i, p in enumerate(cands) if (zone, p) in values]
            out[zone] = max(known)[2] if known else entry.policy_id
        return Assignment(out)

    return pick


@dataclass
class RotationResult:
    """Outcome of a rotation over consecutive periods.

    Attributes
    ----------
    periods : ``[("MM-DD", days)]`` simulated, in order.
    assignments : per period, ``{zone: policy_id}`` (``None``: default controller in that zone).
    selections : per period, the selection (or assignment) that produced its assignment (``None`` where it was
        given as bank indices).
    results : per period, the simulation result (records dropped unless ``keep_records``).
    run_ids : per period, the stored run id (``None`` without a store).
    period_kpis : one row per period: ``period, start, days`` and the KPIs.
    kpis : the KPIs summed over the periods (:func:`sum_kpis`).
    group_id : ties the stored runs.
    wall_s : wall-clock seconds.
    """

    periods: list[tuple[str, int]]
    assignments: list[dict[str, str | None]]
    selections: list[Selection | Assignment | None]
    results: list[SimulationResult]
    run_ids: list[str | None]
    period_kpis: pd.DataFrame
    kpis: dict[str, float]
    group_id: str
    wall_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary: periods, per-period assignments and KPIs, summed KPIs, run ids."""
        return {
            "format": "bsel-rotation/1",
            "periods": [list(p) for p in self.periods],
            "assignments": self.assignments,
            "kpis": self.kpis,
            "period_kpis": self.period_kpis.to_dict("records"),
            "run_ids": self.run_ids,
            "group_id": self.group_id,
            "wall_s": self.wall_s,
        }


def rotate_policies(
    spec,
    library,
    *,
    periods: Sequence[tuple[str, int]],
    logs: LogTable | None = None,
    initial: Sequence[int | None] | Selection | Assignment | None = None,
    config=None,
    reward: str | None = None,
    select_fn: Selector | None = None,
    pick: Picker | None = None,
    rotate: bool = True,
    store=None,
    group_id: str | None = None,
    kind: str = "rotation",
    controller_name: str = "rotation",
    store_timeseries: bool = False,
    controllable: bool = True,
    keep_records: bool = False,
    progress: Callable[[str, int, int], None] | None = None,
    label: str | None = None,
    extra_config: Mapping[str, Any] | None = None,
) -> RotationResult:
    """Algorithm 1: select, simulate a period, select again from its simulated logs, and so on.

    Parameters
    ----------
    spec : the building (:class:`bsel.buildings.BuildingSpec`).
    library : the :class:`~bsel.policies.PolicyLibrary`.
    periods : consecutive periods ``[("MM-DD", days)]`` (:func:`month_periods`, :func:`calendar_periods`).
    logs : the logs the first selection is made from (needed unless ``initial`` is given).
    initial : the first period's assignment (bank indices per runner zone, a Selection or an Assignment);
        selected from ``logs`` when ``None``.
    config : :class:`bsel.selection.SelectionConfig` of the default selector.
    reward : overrides the config's reward (``"heating+cooling"``: NewReward).
    select_fn : injected selection step ``(logs, zones) -> selection`` (replaces the default selector).
    pick : ``pick(selection, period_index)`` maps a Selection to the Assignment deployed in that period
        (e.g. :func:`oracle_pick`); default: the selection's top-1 per zone.
    rotate : ``False`` keeps the first assignment for every period (SimplePolicyTransfer over the periods).
    store, group_id, kind, controller_name, label : where and how each period's run is recorded (a fresh
        ``group_id`` when ``None``).
    store_timeseries : store each period's time series as well.
    controllable : :class:`~bsel.sim.PatchOptions` ``controllable``.
    keep_records : keep each period's records in ``results`` (memory: a month of 15 zones is 45 000 rows).
    progress : ``progress(phase, step, n_steps)``, phase ``"rotation MM-DD"``.
    extra_config : merged into each stored run's config.
    """

    t0 = time.perf_counter()
    if not periods:
        raise ValueError("rotate_policies needs at least one period")
    group_id = group_id or f"rot-{uuid.uuid4().hex[:12]}"
    selector = select_fn
    needs_selector = initial is None or (rotate and len(periods) > 1)
    if selector is None and needs_selector:
        selector = make_selector(library, config, reward)
    ids = list(library.ids)

    def to_indices(selection, zones, period: int) -> list[int | None]:
        chosen = pick(selection, period) if pick is not None and isinstance(selection, Selection) else selection
        return resolve_assignment(library, chosen, zones, strict=False)

    work = tempfile.TemporaryDirectory(prefix="bsel-model-")  # patched copies, removed at the end
    runners: dict[tuple[str, int], Any] = {}
    current: list[int | None] | None = None
    current_selection: Selection | Assignment | None = None
    assignments, selections, results, run_ids, rows = [], [], [], [], []
    for p, (start, days) in enumerate(periods):
        runner = runners.get((start, days))
        if runner is None:
            folder = Path(work.name) / f"p{p}"
            folder.mkdir()
            runner = build_runner(spec, PatchOptions(start=start, days=int(days), controllable=controllable), folder)
            runners = {(start, days): runner}
        zones = list(runner.zones)
        if current is None:
            if initial is None:
                if logs is None:
                    raise ValueError("rotate_policies needs logs or an initial assignment")
                current_selection = selector(logs, zones)
                current = to_indices(current_selection, zones, p)
            elif isinstance(initial, Selection | Assignment):
                current = to_indices(initial, zones, p)
                current_selection = initial
            else:
                current = [None if a is None else int(a) for a in initial]
                if len(current) != len(zones):
                    raise ValueError(f"initial assignment has {len(current)} entries for {len(zones)} zones")
        assignment = {z: (ids[i] if i is not None else None) for z, i in zip(zones, current, strict=True)}
        controller = AssignmentController(library, current)
        cb = (lambda k, n, s=start: progress(f"rotation {s}", k, n)) if progress is not None else None
        config_json = {
            "building": spec.key,
            "start": start,
            "days": int(days),
            "period_index": p,
            "assignment": assignment,
            "rotate": rotate,
            **(dict(extra_config) if extra_config else {}),
        }
        run_id = None
        if store is not None:
            run_id = store.start_run(kind, spec.key, controller_name, config_json, label=label, group_id=group_id)
        try:
            result = runner.run(controller, progress=cb)
            if store is not None:
                result_to_store(store, run_id, result, assignment, timeseries=store_timeseries)
        except BaseException as exc:
            if store is not None:
                try:
                    store.fail_run(run_id, f"{type(exc).__name__}: {exc}")
                except Exception:  # noqa: BLE001
                    pass
            raise
        kpis = result.kpis.to_dict()
        rows.append({"period": p, "start": start, "days": int(days), **kpis})
        assignments.append(assignment)
        selections.append(current_selection)
        run_ids.append(run_id)
        if rotate and p + 1 < len(periods):
            month_logs = records_to_logs(result.records, source=f"simulated {start} +{days}d")
            current_selection = selector(month_logs, zones)
            current = to_indices(current_selection, zones, p + 1)
        if not keep_records:
            result = dataclasses.replace(result, records=result.records.iloc[0:0])
        results.append(result)
    work.cleanup()
    period_kpis = pd.DataFrame(rows)
    return RotationResult(
        periods=[(s, int(d)) for s, d in periods],
        assignments=assignments,
        selections=selections,
        results=results,
        run_ids=run_ids,
        period_kpis=period_kpis,
        kpis=sum_kpis([r.kpis.to_dict() for r in results]),
        group_id=group_id,
        wall_s=time.perf_counter() - t0,
    )
