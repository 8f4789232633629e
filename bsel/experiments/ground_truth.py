"""Ground truth: the true value of each library policy in each zone of a target building (docs/METHOD.md 6).

The value of a policy in a zone is its zone's objective value over the evaluation period (:mod:`bsel.objective`):

- ``"site"`` / ``"source"``: minus the zone's share of the building's HVAC energy (every end use and carrier,
  weighted by the preset's carrier weights) minus the comfort weight times the zone's discomfort; the zone shares
  add up to the building's metered HVAC energy (:mod:`bsel.sim.attribution`).

- ``"heating"`` (reward 3.1): minus the zone's VAV reheat energy (kWh).
- ``"heating+cooling"`` (reward 3.2): minus (the zone's reheat + the cooling energy of the zone's air loop).
  The loop's cooling is attributed to *each* zone it serves in full, exactly as the logs record it (the
  ``cooling_kwh`` column is the air loop's cooling coil energy, the same for all zones of a loop) and as the
  OPE estimators read reward 3.2 from the logs; no share is apportioned, so the values of zones on one loop
  differ only by their reheat plus the loop cooling their policies cause.

Every run yields both rewards' values, and both are stored; the sweep is resumable per reward setting.

Protocols
---------
``"all-zones"`` (cheap): one run per policy with that policy in every zone (or in each of ``zones``; the rest
run the default), each zone scored on its own energy. ``"one-zone"`` (the thesis's, exact, costly): the policy
controls one zone, the others run the default controller; policies x zones runs. :func:`compare_protocols`
measures how far apart their rankings are (Spearman per zone).

Runs go through :func:`bsel.parallel.run_parallel` (Ray, one CPU per simulation); each is a stored
run (kind ``'ground_truth'``, controller ``'policy:<id>'`` or ``'policy:<id>@<zone>'``) with its KPIs and zone
results, and the values go to the store's ``ground_truth`` table with the run's id and the policy's content
digest (:attr:`bsel.policies.PolicyLibrary.policy_digests`). Tasks whose (policy, zone) values are all in the
store already *for the same weights* are skipped, so an interrupted sweep resumes where it stopped and a retrained
library (same ids, new weights) is simulated again.

Readers of stored ground truth (:func:`metrics_table`, :func:`compare_protocols`, :func:`metrics_for_logs`, the app)
pass the digests of the library they measure, so values of other weights are never used.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from bsel.objective import get_objective
from bsel.ope.metrics import ranking_metrics, spearman
from bsel.parallel import execute, fail_stored_run
from bsel.sim import PatchOptions
from bsel.validation.sweeps import SimTask, simulate_task, stack_policies

__all__ = [
    "PROTOCOLS",
    "REWARDS",
    "GroundTruthResult",
    "best_assignment",
    "building_name",
    "compare_protocols",
    "ground_truth",
    "library_subset",
    "metrics_table",
    "pick_policies",
    "ground_truth_summary",
    "metrics_for_logs",
    "stored_truth",
    "summarize_metrics",
    "zone_values",
]

PROTOCOLS = ("all-zones", "one-zone")
#: Objectives whose ground truth is stored: the presets with fixed weights (``cost`` and ``carbon`` take the
#: user's weights, so their values are not kept).
REWARDS = ("site", "source", "heating", "heating+cooling")


def building_name(spec) -> str:
    """The name a building's results are stored under: its registry key, or the model file's stem."""
    return spec.key if spec.key != "custom" else spec.model_path.stem


def zone_values(zone_kpis: pd.DataFrame, reward: str) -> pd.Series:
    """Per-zone values (higher is better) of a run's per-zone KPIs under the objective ``reward``."""
    if reward not in REWARDS:
        raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
    objective = get_objective(reward)
    columns = {c: zone_kpis[c].to_numpy(float) for c in zone_kpis.columns if c.endswith("_kwh") or c.endswith("_kh")}
    return pd.Series(objective.zone_rewards(columns), index=zone_kpis["zone"].to_numpy())


def pick_policies(library, policies: int | Sequence[int | str] | None = None, *, sample: bool = False, seed: int = 0):
    """Library indices to evaluate: all (``None``), the first N or a seeded sample of N (``sample=True``) for an
    int, or the given indices / policy ids."""
    n = len(library.ids)
    if policies is None:
        return np.arange(n)
    if isinstance(policies, int | np.integer) and not isinstance(policies, bool):
        k = min(int(policies), n)
        if k < 1:
            raise ValueError(f"policies must be >= 1, got {policies}")
        if sample:
            return np.sort(np.random.default_rng(seed).choice(n, size=k, replace=False))
        return np.arange(k)
    index_of = {pid: i for i, pid in enumerate(library.ids)}
    out = []
    for p in policies:
        if isinstance(p, str):
            if p not in index_of:
                raise KeyError(f"policy {p!r} is not in the library")
            out.append(index_of[p])
        else:
            if not 0 <= int(p) < n:
                raise IndexError(f"policy index {p} outside the library (0..{n - 1})")
            out.append(int(p))
    return np.array(sorted(set(out)), dtype=np.int64)


def library_subset(library, idx: Sequence[int]):
    """An in-memory :class:`~bsel.policies.PolicyLibrary` of the policies at ``idx`` (manifest rows, bank,
    visited states), e.g. to select among the policies a budget evaluated. Its visited states are loaded now,
    so the object can be sent to Ray workers as is."""
    from bsel.policies import PolicyLibrary

    idx = [int(i) for i in idx]
    sub = PolicyLibrary(
        library.directory, library.manifest.iloc[idx].reset_index(drop=True), library.bank.subset(idx), library.info
    )
    for run_id in dict.fromkeys(sub.manifest["run_id"]):
        sub._states[run_id] = library._run_states(run_id)
    return sub


@dataclass
class GroundTruthResult:
    """Outcome of :func:`ground_truth`.

    Attributes
    ----------
    values : ``policy_id, zone, value, run_id, policy_digest`` of the requested reward, one row per evaluated
        (policy, zone) (from the store when there is one: earlier values of the same weights included).
    n_tasks, n_skipped, n_run, n_failed : tasks of the sweep, skipped as already stored, run, failed.
    wall_s : wall-clock seconds of the sweep.
    failures : ``(task key, error text)`` of failed tasks.
    """

    values: pd.DataFrame
    n_tasks: int
    n_skipped: int
    n_run: int
    n_failed: int
    wall_s: float
    failures: list[tuple[str, str]] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        return {
            "n_tasks": self.n_tasks,
            "n_skipped": self.n_skipped,
            "n_run": self.n_run,
            "n_failed": self.n_failed,
            "n_values": len(self.values),
            "wall_s": self.wall_s,
            "failures": self.failures,
        }


def ground_truth(
    spec,
    library,
    start: str = "01-01",
    days: int = 31,
    protocol: str = "all-zones",
    reward: str = "heating",
    policies: int | Sequence[int | str] | None = None,
    zones: Iterable[str] | None = None,
    workers: int | None = 2,
    store=None,
    ray_address: str | None = None,
    *,
    sample: bool = False,
    seed: int = 0,
    controllable: bool = True,
    progress: bool = True,
    raise_errors: bool = True,
) -> GroundTruthResult:
    """Simulate library policies in the target building and store their true values per zone.

    Parameters
    ----------
    spec : the target building (:class:`bsel.buildings.BuildingSpec`).
    library : the :class:`~bsel.policies.PolicyLibrary`.
    start, days : the evaluation period.
    protocol : ``"all-zones"`` or ``"one-zone"`` (module docstring).
    reward : the reward whose values are returned and whose stored values decide what is skipped; both
        rewards' values are stored.
    policies : ``None`` (all), N (the first N, or a seeded sample with ``sample=True``), or indices / ids.
    zones : the zones evaluated (default all VAV zones); with ``"all-zones"`` the others run the default.
    workers : Ray workers (one simulation each); ``0`` runs in this process without Ray.
    store : a :class:`~bsel.store.ResultsStore` (needed to resume; without one nothing is kept).
    ray_address : join a running Ray cluster instead of starting a local one.
    sample, seed : see ``policies``.
    controllable : :class:`~bsel.sim.PatchOptions` ``controllable``.
    progress : tqdm bar over finished runs.
    raise_errors : raise :class:`~bsel.parallel.SweepError` at the end if a run failed (the others
        are stored).
    """
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
    if reward not in REWARDS:
        raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
    PatchOptions(start=start, days=int(days)).period()
    t0 = time.perf_counter()
    building = building_name(spec)
    all_zones = list(spec.load().zone_names)
    if zones is None:
        wanted = all_zones
    else:
        by_lower = {z.lower(): z for z in all_zones}
        wanted = []
        for z in zones:
            if z.lower() not in by_lower:
                raise KeyError(f"zone {z!r} is not a VAV zone of {building}")
            wanted.append(by_lower[z.lower()])
    idx = pick_policies(library, policies, sample=sample, seed=seed)
    bank = library.bank
    digests = dict(zip(bank.ids, library.policy_digests, strict=True))
    done: set[tuple[str, str]] = set()
    if store is not None:
        done = store.has_ground_truth(building, start, int(days), protocol, reward, digests)

    tasks: list[SimTask] = []
    n_total = 0
    for p in idx:
        pid = bank.ids[int(p)]
        groups = [wanted] if protocol == "all-zones" else [[z] for z in wanted]
        for scored in groups:
            n_total += 1
            if all((pid, z) in done for z in scored):
                continue
            state, ids = stack_policies(bank, [int(p)])
            tasks.append(
                SimTask(
                    key=pid if protocol == "all-zones" else f"{pid}@{scored[0]}",
                    spec=spec,
                    start=start,
                    days=int(days),
                    assignment={z: 0 for z in scored},
                    policies=state,
                    policy_ids=ids,
                    controllable=controllable,
                    meta={"policy_id": pid, "policy_digest": digests[pid], "zones": list(scored)},
                )
            )

    collected: list[pd.DataFrame] = []
    failures: list[tuple[str, str]] = []

    def config_of(task: SimTask) -> dict[str, Any]:
        return {
            "building": building,
            "model": spec.model_path.name,
            "weather": spec.weather_path.name,
            "start": start,
            "days": int(days),
            "protocol": protocol,
            "policy_id": task.meta["policy_id"],
            "policy_digest": task.meta["policy_digest"],
            "zones": task.meta["zones"],
            "controllable": controllable,
            "library": str(getattr(library, "directory", "")),
        }

    def on_submit(task: SimTask):
        if store is None:
            return None
        controller = f"policy:{task.key}"
        return store.start_run("ground_truth", building, controller, config_of(task), label=protocol)

    def on_done(task: SimTask, out, run_id) -> None:
        scored = task.meta["zones"]
        rows = []
        for rw in REWARDS:
            vals = zone_values(out.zone_kpis, rw)
            for z in scored:
                rows.append(
                    {
                        "building": building,
                        "period_start": start,
                        "days": int(days),
                        "protocol": protocol,
                        "reward": rw,
                        "policy_id": task.meta["policy_id"],
                        "policy_digest": task.meta["policy_digest"],
                        "zone": z,
                        "value": float(vals[z]),
                        "run_id": run_id,
                    }
                )
        frame = pd.DataFrame(rows)
        if store is not None:
            from bsel.validation import zone_frame_from_kpis

            store.finish_run(run_id, out.kpis, zone_frame_from_kpis(out.zone_kpis), None)
            store.put_ground_truth(frame)
        collected.append(frame[frame["reward"] == reward])

    execute(
        simulate_task,
        tasks,
        workers=workers,
        ray_address=ray_address,
        on_submit=on_submit,
        on_done=on_done,
        on_error=fail_stored_run(store, failures),
        progress=progress,
        desc=f"ground truth {building} {protocol}",
        raise_errors=raise_errors,
    )
    columns = ["policy_id", "zone", "value", "run_id", "policy_digest"]
    if store is not None:
        values = store.ground_truth(building, start, int(days), protocol, reward, digests)
        keep = {bank.ids[int(p)] for p in idx}
        values = values[values["policy_id"].isin(keep) & values["zone"].isin(wanted)].reset_index(drop=True)
    elif collected:
        values = pd.concat(collected, ignore_index=True)[columns]
    else:
        values = pd.DataFrame(columns=columns)
    return GroundTruthResult(
        values=values,
        n_tasks=n_total,
        n_skipped=n_total - len(tasks),
        n_run=len(tasks) - len(failures),
        n_failed=len(failures),
        wall_s=time.perf_counter() - t0,
        failures=failures,
    )


def compare_protocols(
    store, building: str, period_start: str, days: int, reward: str = "heating", *, digests
) -> pd.DataFrame:
    """How far the one-zone and all-zones rankings are apart: per zone, the Spearman correlation of the two
    protocols' values over the policies both have, and ``n_policies``. ``attrs["mean_spearman"]`` holds the
    mean over zones.

    ``digests`` is the library compared (a :class:`~bsel.policies.PolicyLibrary` or a mapping ``policy_id ->``
    :attr:`~bsel.policies.PolicyLibrary.policy_digests`): only stored values of exactly those weights are used.
    """
    one = store.ground_truth(building, period_start, int(days), "one-zone", reward, digests)
    allz = store.ground_truth(building, period_start, int(days), "all-zones", reward, digests)
    joined = one.merge(allz, on=["policy_id", "policy_digest", "zone"], suffixes=("_one", "_all"))
    rows = []
    for zone, g in joined.groupby("zone", sort=True):
        rows.append(
            {
                "zone": zone,
                "spearman": spearman(g["value_all"].to_numpy(), g["value_one"].to_numpy()),
                "n_policies": len(g),
                "best_one_zone": g.loc[g["value_one"].idxmax(), "policy_id"],
                "best_all_zones": g.loc[g["value_all"].idxmax(), "policy_id"],
            }
        )
    out = pd.DataFrame(rows, columns=["zone", "spearman", "n_policies", "best_one_zone", "best_all_zones"])
    out.attrs["mean_spearman"] = float(out["spearman"].mean()) if len(out) else float("nan")
    return out


def best_assignment(truth: pd.DataFrame) -> dict[str, str]:
    """Best GT: per zone, the policy with the highest true value (``truth``: ``policy_id, zone, value``)."""
    best = truth.loc[truth.groupby("zone")["value"].idxmax()]
    return dict(zip(best["zone"], best["policy_id"], strict=True))


def metrics_table(
    store,
    building: str,
    period_start: str,
    days: int,
    protocol: str,
    reward: str,
    scores_df: pd.DataFrame,
    ks: Sequence[int] = (1, 5),
    *,
    digests,
) -> pd.DataFrame:
    """Spearman and normalised Regret@k per (zone, method) of scores against the stored ground truth.

    Parameters
    ----------
    store : the :class:`~bsel.store.ResultsStore` holding the ground truth.
    building, period_start, days, protocol, reward : the ground-truth setting.
    scores_df : ``policy_id, zone, method, score`` (e.g. :func:`bsel.selection.rank_all` frames of several
        methods concatenated).
    ks : the k of the Regret@k columns.
    digests : the library that was scored (a :class:`~bsel.policies.PolicyLibrary` or a mapping ``policy_id ->``
        :attr:`~bsel.policies.PolicyLibrary.policy_digests`): only stored values of exactly those weights are
        used.

    Returns
    -------
    DataFrame ``zone, method, spearman, regret@<k>..., n_policies`` (see
    :func:`bsel.ope.metrics.ranking_metrics`).

    Raises
    ------
    LookupError
        If the store has no value of these weights in the setting (saying so when it has values of other weights
        of the same policy ids: the library was retrained).
    """
    truth = stored_truth(store, building, period_start, days, protocol, reward, digests)
    return ranking_metrics(scores_df[["policy_id", "zone", "method", "score"]], truth, ks=ks)


def stored_truth(store, building: str, period_start: str, days: int, protocol: str, reward: str, digests):
    """The stored values of one setting for the weights in ``digests`` (see :func:`metrics_table`); a
    :class:`LookupError` that tells "never simulated" from "simulated with other weights" when there are none."""
    truth = store.ground_truth(building, period_start, int(days), protocol, reward, digests)
    if truth.empty:
        setting = f"{building} {period_start} +{days} d ({protocol}, {reward})"
        if store.ground_truth(building, period_start, int(days), protocol, reward).empty:
            raise LookupError(f"no ground truth for {setting}: run ground_truth first")
        raise LookupError(
            f"no ground truth for {setting} of these policies' weights: the stored values were simulated with "
            "other weights under the same policy ids (the library was retrained?); run ground_truth again"
        )
    return truth


def summarize_metrics(table: pd.DataFrame) -> pd.DataFrame:
    """Mean and standard deviation over zones of each metric, per method."""
    cols = [c for c in table.columns if c == "spearman" or c.startswith("regret@")]
    agg = table.groupby("method")[cols].agg(["mean", "std"])
    agg.columns = [f"{c}_{s}" for c, s in agg.columns]
    agg["n_zones"] = table.groupby("method").size()
    return agg.reset_index()


def ground_truth_summary(
    spec,
    library,
    store,
    start: str = "01-01",
    days: int = 31,
    protocol: str = "all-zones",
    reward: str = "heating",
    policies: int | None = None,
    *,
    sample: bool = False,
    seed: int = 0,
    zones: Sequence[str] | None = None,
    workers: int | None = 2,
    ray_address: str | None = None,
    progress: bool = True,
    best: bool = False,
) -> dict[str, Any]:
    """``bsel ground-truth``: :func:`ground_truth` of ``library`` in ``spec`` into ``store`` (a
    :class:`~bsel.store.ResultsStore`); returns :meth:`GroundTruthResult.summary` plus the setting, and with
    ``best`` the ``"best_gt"`` of :func:`best_gt_check` (how much the library could give with perfect selection,
    by this ground truth)."""
    res = ground_truth(
        spec,
        library,
        start,
        int(days),
        protocol,
        reward,
        policies,
        zones,
        workers,
        store,
        ray_address,
        sample=sample,
        seed=seed,
        progress=progress,
    )
    out = {
        "building": building_name(spec),
        "start": start,
        "days": int(days),
        "protocol": protocol,
        "reward": reward,
        **res.summary(),
    }
    if best:
        out["best_gt"] = best_gt_check(spec, library, res.values, start, int(days), reward)
    return out


def best_gt_check(spec, library, truth: pd.DataFrame, start: str, days: int, objective: str) -> dict[str, Any]:
    """Best GT simulated: per zone the policy with the highest true value (:func:`best_assignment`), all zones
    together, against the default controller over the same period, judged by ``objective`` (no guard; a thesis
    reward, which counts part of the energy only, is judged by ``site``). The combination of per-zone bests can
    do worse than its parts under the all-zones protocol.

    Returns ``{"assignment": {zone: policy_id}, "total_kwh", "default_total_kwh", "change_total_kwh" (relative),
    "discomfort_kh", "default_discomfort_kh", "improvement"}``; energies in kWh, discomfort in K*h per zone."""
    from bsel.objective import THESIS_OBJECTIVES
    from bsel.selection import Assignment
    from bsel.validation import validate

    assignment = best_assignment(truth)
    judged_by = objective if objective not in THESIS_OBJECTIVES else "site"
    report = validate(spec, Assignment(assignment), library, start, days, None, objective=judged_by)
    default, selected = report.default, report.selected
    return {
        "assignment": assignment,
        "total_kwh": float(selected["total_kwh"]),
        "default_total_kwh": float(default["total_kwh"]),
        "change_total_kwh": float(selected["total_kwh"]) / float(default["total_kwh"]) - 1.0,
        "discomfort_kh": float(selected["discomfort_kh"]),
        "default_discomfort_kh": float(default["discomfort_kh"]),
        "improvement": bool(report.verdict["improvement"]),
    }


def metrics_for_logs(
    spec,
    library,
    store,
    logs,
    start: str = "01-01",
    days: int = 31,
    protocol: str = "all-zones",
    reward: str = "heating",
    methods: Sequence[str] | None = None,
    *,
    ks: Sequence[int] = (1, 5),
    selection_options: dict[str, Any] | None = None,
) -> pd.DataFrame:
    """``bsel metrics``: score the policies of ``library`` that have ground truth of their current weights in the
    given setting with each method on ``logs`` (a :class:`~bsel.logs.LogTable`;
    :func:`bsel.selection.rank_all`, objective ``reward``) and return :func:`metrics_table`;
    ``attrs["summary"]`` holds :func:`summarize_metrics`."""
    from bsel.ope import METHODS
    from bsel.selection import SelectionConfig, rank_all

    name = building_name(spec)
    truth = stored_truth(store, name, start, days, protocol, reward, library)
    lib = library_subset(library, pick_policies(library, sorted(set(truth["policy_id"]))))
    wanted = [z for z in logs.zones if z in set(truth["zone"])]
    config = SelectionConfig.from_dict({**(selection_options or {}), "reward": reward})
    scores = pd.concat([rank_all(lib, logs, m, config, zones=wanted) for m in (methods or METHODS)], ignore_index=True)
    result = metrics_table(store, name, start, int(days), protocol, reward, scores, ks=ks, digests=lib)
    result.attrs["summary"] = summarize_metrics(result)
    return result
