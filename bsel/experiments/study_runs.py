"""The study's simulations, stored once and found again: what makes ``bsel experiments thesis`` resumable.

Every simulation the results document needs besides the ground truth (the default controller, fixed fractions,
selected and Best GT assignments, the guard's decisions) is a run of kind :data:`STUDY_KIND` in the results
store, keyed by what it simulated: the building, the period, and per zone the *digest* of the policy's weights
(or the fixed fraction). A rerun of the document, or of another part that needs the same simulation, reads the
stored KPIs instead of simulating again; a retrained library has other digests, so its runs are simulated anew.
The guard's decisions (which zones it handed back, and the KPIs of what it kept) are runs of kind
:data:`GUARD_KIND`, found again the same way.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from bsel.selection import Assignment
from bsel.store.schema import KPI_COLUMNS

__all__ = ["GUARD_KIND", "STUDY_KIND", "StudyRuns"]

#: ``runs.kind`` of the study's simulations.
STUDY_KIND = "study"
#: ``runs.kind`` of the study's guard decisions (the decision is in the run's configuration).
GUARD_KIND = "study-guard"


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, default=str)


def _kpi_dict(values: Mapping[str, Any]) -> dict[str, float | None]:
    """The store's KPI columns of a run, as a fresh run's and a stored run's KPIs alike (``None``: absent); the
    store's ``energy_accounting`` marker, which only stored runs carry, is left out."""
    out = {}
    for k in KPI_COLUMNS:
        if k == "energy_accounting":
            continue
        v = values.get(k)
        out[k] = None if v is None or v != v else float(v)
    return out


@dataclass
class StudyRuns:
    """Simulate candidates of one library in the study's buildings, through the results store.

    Attributes
    ----------
    library : the :class:`~bsel.policies.PolicyLibrary` (or subset) the assignments' policy ids belong to.
    store : a :class:`~bsel.store.ResultsStore`, or ``None`` (nothing kept, nothing reused).
    workers, ray_address : parallel simulations (see :func:`bsel.parallel.execute`).
    progress : tqdm bars.
    simulated, reused : counts of simulations run by this object and found in the store.
    """

    library: Any
    store: Any = None
    workers: int | None = 2
    ray_address: str | None = None
    progress: bool = False
    simulated: int = 0
    reused: int = 0
    _digest: dict[str, str] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self._digest = dict(zip(self.library.ids, self.library.policy_digests, strict=True))

    # ----------------------------------------------------------------------------------------- keys

    def key(self, spec, start: str, days: int, candidate: Assignment | float) -> dict[str, Any]:
        """What a simulation ran: building, fingerprint, period and the candidate (digests or a fraction)."""
        base = {"building": spec.key, "fingerprint": spec.fingerprint, "start": start, "days": int(days)}
        if isinstance(candidate, Assignment):
            chosen = {z: p for z, p in candidate.assignment().items() if p is not None}
            unknown = sorted(set(chosen.values()) - set(self._digest))
            if unknown:
                raise KeyError(f"policies not in the library: {', '.join(unknown)}")
            return {**base, "assignment": {z: self._digest[p] for z, p in sorted(chosen.items())}}
        return {**base, "fixed_fraction": round(float(candidate), 6)}

    def _stored(self, kind: str, building: str) -> dict[str, str]:
        """canonical key -> run id of the done runs of ``kind`` in ``building`` (the newest per key)."""
        if self.store is None:
            return {}
        runs = self.store.list_runs(kind=kind, building=building, status="done")
        found: dict[str, str] = {}
        for run_id, config_json in zip(runs["run_id"], runs["config_json"], strict=True):
            found.setdefault(_canonical(json.loads(config_json).get("key")), run_id)
        return found

    # ----------------------------------------------------------------------------------------- runs

    def kpis(self, spec, start: str, days: int, candidates: Mapping[str, Assignment | float]) -> dict[str, dict]:
        """KPIs (RunKPIs as dicts) of every candidate (label -> :class:`Assignment` or a fixed fraction) over
        ``start + days``, simulated in parallel where the store has none."""
        from bsel.parallel import execute, fail_stored_run
        from bsel.validation.candidates import candidate_tasks
        from bsel.validation.sweeps import simulate_task

        keys = {label: self.key(spec, start, days, c) for label, c in candidates.items()}
        stored = self._stored(STUDY_KIND, spec.key)
        out: dict[str, dict] = {}
        found = {label: stored[_canonical(k)] for label, k in keys.items() if _canonical(k) in stored}
        if found:
            frame = self.store.kpis(list(found.values())).set_index("run_id")
            for label, run_id in found.items():
                out[label] = _kpi_dict(frame.loc[run_id])
                self.reused += 1
        todo = {label: c for label, c in candidates.items() if label not in out}
        tasks = candidate_tasks(
            spec,
            start,
            days,
            assignments={lb: c for lb, c in todo.items() if isinstance(c, Assignment)},
            fractions={lb: float(c) for lb, c in todo.items() if not isinstance(c, Assignment)},
            library=self.library,
        )

        def on_submit(task):
            if self.store is None:
                return None
            return self.store.start_run(STUDY_KIND, spec.key, task.key, {"key": keys[task.key]}, label=task.key)

        def on_done(task, result, run_id):
            out[task.key] = _kpi_dict(result.kpis)
            self.simulated += 1
            if self.store is not None:
                from bsel.validation import zone_frame_from_kpis

                self.store.finish_run(run_id, result.kpis, zone_frame_from_kpis(result.zone_kpis), None)

        if tasks:
            execute(
                simulate_task,
                tasks,
                workers=self.workers,
                ray_address=self.ray_address,
                on_submit=on_submit,
                on_done=on_done,
                on_error=fail_stored_run(self.store),
                progress=self.progress,
                desc=f"{spec.key} {start} +{days} d",
            )
        return {label: out[label] for label in candidates}

    def guard(
        self,
        spec,
        start: str,
        days: int,
        assignment: Assignment,
        objective: str,
        *,
        default_kpis: Mapping[str, float],
        selected_kpis: Mapping[str, float],
    ) -> dict[str, Any]:
        """The guard's decision on ``assignment`` over the period (:func:`~bsel.validation.guard_assignment`,
        judged by ``objective``), as :meth:`GuardResult.to_dict`; stored and found again by its key."""
        from bsel.validation.guard import guard_assignment

        key = {**self.key(spec, start, days, assignment), "objective": objective}
        stored = self._stored(GUARD_KIND, spec.key)
        if _canonical(key) in stored:
            self.reused += 1
            return dict(self.store.get_run(stored[_canonical(key)])["config"]["decision"])
        t0 = time.perf_counter()
        result = guard_assignment(
            spec,
            self.library,
            assignment,
            dict(default_kpis),
            dict(selected_kpis),
            start,
            days,
            objective=objective,
            workers=self.workers,
            ray_address=self.ray_address,
        )
        self.simulated += result.runs
        decision = {**result.to_dict(), "wall_s": time.perf_counter() - t0}
        if self.store is not None:
            run_id = self.store.start_run(
                GUARD_KIND, spec.key, "guarded", {"key": key, "decision": decision}, label=f"guard {objective}"
            )
            kpis = {k: v for k, v in result.kpis.items() if k in KPI_COLUMNS}
            self.store.finish_run(run_id, kpis, pd.DataFrame({"zone": []}), None)
        return decision
