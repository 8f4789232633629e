"""What the parts of the results document share: the library, the logs, the ground truth, the selections and the
simulations, each made once per run of ``bsel experiments thesis`` (and the simulations and ground truth once per
results store: :mod:`bsel.experiments.study_runs`).

Periods are ``(start, days)`` with ``start`` as ``MM-DD``; logs are named by ``(building, start, days, band)``, where
``band`` is the half-width of the exploration around the building's own minimum fraction (0: the building's own
controller, as a BMS logs it).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from bsel.experiments.ground_truth import ground_truth
from bsel.experiments.seasonality import select_task
from bsel.experiments.study_runs import StudyRuns
from bsel.selection import Selection

__all__ = ["LogKey", "StudyContext", "log_task", "month_period"]

#: ``(building, start MM-DD, days, exploration band)``.
LogKey = tuple[str, str, int, float]


def month_period(month: int, like: str, days: int) -> tuple[str, int]:
    """The period of ``month`` that starts on the day of month of ``like`` (``MM-DD``) and lasts ``days``."""
    return f"{int(month):02d}-{like.split('-')[1]}", int(days)


def log_task(item: tuple) -> Any:
    """A Ray task: logs of ``(spec, start, days, band, seed)``: the building's own controller, with seeded uniform
    exploration of half-width ``band`` around its minimum fraction when ``band > 0``; a
    :class:`~bsel.logs.LogTable`."""
    from bsel.logs.generate import ExplorationController
    from bsel.sim import PatchOptions, build_runner
    from bsel.validation.rotation import records_to_logs

    spec, start, days, band, seed = item
    runner = build_runner(spec, PatchOptions(start=start, days=int(days)))
    controller = ExplorationController(float(band), int(seed)) if band > 0 else None
    result = runner.run(controller)
    how = "default" if band == 0 else f"default + uniform(+-{band:g})"
    return records_to_logs(result.records, source=f"{spec.key} {how} {start} +{days}d")


@dataclass
class StudyContext:
    """The shared state of one document run.

    Attributes
    ----------
    budget : the :class:`~bsel.experiments.thesis.ThesisBudget`.
    lib : the library (subset) every part uses; ``lib_ref`` its Ray object reference (or itself).
    specs : building name -> :class:`~bsel.buildings.BuildingSpec` (every building of the run).
    store : the :class:`~bsel.store.ResultsStore` (``None``: nothing kept).
    options : selection options common to every selection (the objective and methods are added per call).
    zones : restrict selections and ground truth to these zones (``None``: all).
    workers, ray_address, progress : parallelism and progress bars.
    runs : the stored simulations (:class:`StudyRuns`).
    """

    budget: Any
    lib: Any
    lib_ref: Any
    specs: dict[str, Any]
    store: Any
    options: dict[str, Any]
    zones: list[str] | None
    workers: int | None
    ray_address: str | None
    progress: bool
    runs: StudyRuns = None  # type: ignore[assignment]
    gt_runs: int = 0
    _logs: dict[LogKey, Any] = field(default_factory=dict, repr=False)
    _truth: dict[tuple, pd.DataFrame] = field(default_factory=dict, repr=False)
    _selections: dict[tuple, Selection] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if self.runs is None:
            self.runs = StudyRuns(self.lib, self.store, self.workers, self.ray_address, self.progress)

    def spec(self, building: str):
        """The building's spec (loaded on first use)."""
        if building not in self.specs:
            from bsel.buildings import get_building

            self.specs[building] = get_building(building)
        return self.specs[building]

    # ----------------------------------------------------------------------------------------- logs

    def logs(self, keys: Iterable[LogKey]) -> dict[LogKey, Any]:
        """The logs of every key, simulated in parallel where this run has not made them yet."""
        from bsel.parallel import execute_in_order

        keys = list(dict.fromkeys(keys))
        todo = [k for k in keys if k not in self._logs]
        items = [(self.spec(b), s, d, float(band), self.budget.seed) for b, s, d, band in todo]
        tables = execute_in_order(
            log_task, items, workers=self.workers, ray_address=self.ray_address, progress=self.progress, desc="logs"
        )
        self._logs.update(zip(todo, tables, strict=True))
        return {k: self._logs[k] for k in keys}

    # ----------------------------------------------------------------------------------------- ground truth

    def truth(self, building: str, start: str, days: int, reward: str, protocol: str | None = None) -> pd.DataFrame:
        """Ground-truth values (``policy_id, zone, value``; higher is better) of every policy of the run in every
        zone over the period, under ``reward``; simulated where the store has none."""
        protocol = protocol or self.budget.gt_protocol
        key = (building, start, int(days), reward, protocol)
        if key not in self._truth:
            res = ground_truth(
                self.spec(building),
                self.lib,
                start,
                int(days),
                protocol,
                reward,
                zones=self.zones,
                workers=self.workers,
                store=self.store,
                ray_address=self.ray_address,
                progress=self.progress,
            )
            self.gt_runs += res.n_run
            self._truth[key] = res.values
        return self._truth[key]

    # ----------------------------------------------------------------------------------------- selections

    def selections(self, requests: Sequence[tuple[LogKey, str, str, str]]) -> dict[tuple, Selection]:
        """Two-step selections of ``(log key, objective, step-3 method, step-5 method)`` (the step-3 method ranks
        the clusters, the step-5 one the policies in the top cluster), made in parallel where this run has not made
        them yet."""
        from bsel.parallel import execute_in_order

        requests = list(dict.fromkeys(requests))
        logs = self.logs([r[0] for r in requests])
        todo = [r for r in requests if r not in self._selections]
        items = []
        for log_key, objective, step3, step5 in todo:
            opts = {**self.options, "reward": objective, "step3_method": step3, "step5_method": step5}
            items.append((self.lib_ref, logs[log_key], opts, self.zones, log_key[0]))
        made = execute_in_order(
            select_task, items, workers=self.workers, ray_address=self.ray_address, progress=self.progress,
            desc="selections",
        )  # fmt: skip
        self._selections.update(zip(todo, made, strict=True))
        return {r: self._selections[r] for r in requests}
