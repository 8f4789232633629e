"""The seasonality study (thesis 5.2, Figure 5.6; METHOD.md 7), budget-controlled.

For each *log month* m: logs of the default controller from the first ``log_days`` days of m; from them, the
per-zone selection of each approach is deployed over the *evaluation year* (the ``eval_months``, each cut to
its first ``eval_days`` days under a budget), and the approach's annual energy is the sum over the evaluated
periods. Approaches:

- ``SimplePolicyTransfer``: select once (reward 3.1) and keep the assignment all year.
- ``NewReward``: the same with reward 3.2 (heating + the air loop's cooling).
- ``PolicyRotation``: Algorithm 1, re-selecting before each evaluated period from the previous one's simulated
  logs (:func:`bsel.validation.rotation.rotate_policies`); ``PolicyRotation+NewReward`` with reward 3.2.
- each of these ``+oracle``: per zone, the truly best of the selection's top-k (k = 5) by ground truth: the
  annual (budgeted) ground truth for the fixed approaches, the period's own ground truth for rotation (as the
  thesis judged each month by its own brute-force ranking).
- baselines ``Default`` (the building's controller) and ``Best GT`` (per zone the policy with the best annual
  ground-truth value).
- deployable replacements of the oracle (beyond the thesis), from the SimplePolicyTransfer and NewReward
  selections: ``Ensemble-mean`` / ``Ensemble-median`` (the top-k's mean / median deterministic action,
  :class:`~bsel.validation.controllers.EnsembleController`) and ``UCB`` (a per-zone UCB1 bandit over the top-k arms
  switching daily in the running building, warm-started in the order of the selection's scores,
  :class:`~bsel.validation.controllers.UCBController`; its energy includes the exploration it costs), and
  ``Guard`` (the product's guard, :func:`bsel.validation.guard.guard_assignment`, run over the logs' own period
  and judged by the ``site`` objective: zones whose policy does not help there go back to the default controller,
  and the guarded assignment is kept all year).

Ground truth comes from :func:`bsel.experiments.ground_truth.ground_truth` (all-zones protocol by default), one
setting per evaluated period, summed per (policy, zone) for the annual value. Every chain (one approach for one
log month) is a Ray task; each is recorded as one run in the store (kind ``'seasonality'``, KPIs summed over the
year) and a chain already done with the same configuration is not run again.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from bsel.experiments.ground_truth import best_assignment, building_name, ground_truth, library_subset, pick_policies
from bsel.parallel import execute, fail_stored_run, ray_session
from bsel.selection import Assignment, Selection
from bsel.validation.rotation import month_periods, oracle_pick, records_to_logs, rotate_policies, sum_kpis
from bsel.validation.sweeps import SimTask, simulate_task

__all__ = [
    "APPROACHES",
    "REPLACEMENTS",
    "Chain",
    "SeasonalityBudget",
    "SeasonalityResult",
    "run_chain",
    "seasonality_study",
    "summarize",
]

APPROACHES = ("SimplePolicyTransfer", "PolicyRotation", "NewReward", "PolicyRotation+NewReward")
REPLACEMENTS = ("Ensemble-mean", "Ensemble-median", "UCB", "Guard")
#: Chain mode of each replacement.
_REPLACEMENT_MODE = {
    "Ensemble-mean": "ensemble-mean",
    "Ensemble-median": "ensemble-median",
    "UCB": "ucb",
    "Guard": "guarded",
}
#: What the guard judges by: the product's objective (what the building spends, plus comfort).
GUARD_OBJECTIVE = "site"
_REWARD = {
    "SimplePolicyTransfer": "heating",
    "PolicyRotation": "heating",
    "NewReward": "heating+cooling",
    "PolicyRotation+NewReward": "heating+cooling",
}


@dataclass(frozen=True)
class SeasonalityBudget:
    """How much of the study to run (the thesis: every month's logs, a full year evaluated, ~480 policies).

    Attributes
    ----------
    log_months : months whose logs feed the selection [thesis: 1..12].
    log_days : days of default-controller logs from the start of each log month [15].
    eval_months : months simulated for the annual energy [1..12].
    eval_days : days simulated from the start of each evaluated month (``None``: the whole month).
    n_policies : library policies considered (``None``: all); the selection, the oracle and Best GT all work
        on this subset, because ground truth is only known for it.
    sample_policies : draw the ``n_policies`` as a seeded sample (else the first N).
    top_k : length of the top-k list the oracle and its replacements choose from [5].
    approaches : which of :data:`APPROACHES` to run.
    oracle : also run each approach with the top-k oracle.
    replacements : which of :data:`REPLACEMENTS` to run.
    replacement_bases : the approaches whose selections the replacements use.
    ucb_c, ucb_interval_steps : UCB exploration weight and steps between arm switches (96 = a day).
    gt_protocol : ground-truth protocol for the oracle and Best GT.
    selection : keyword options of :class:`bsel.selection.SelectionConfig` (reward and top-k are set here).
    seed : the one seed (policy sample, selection).
    first_day : where the logs and each evaluated period start in their month: a day number, or ``"monday"``
        (the first Monday; for short budgeted periods, which would otherwise often fall on a weekend).
    """

    log_months: tuple[int, ...] = tuple(range(1, 13))
    log_days: int = 15
    eval_months: tuple[int, ...] = tuple(range(1, 13))
    eval_days: int | None = None
    n_policies: int | None = None
    sample_policies: bool = True
    top_k: int = 5
    approaches: tuple[str, ...] = APPROACHES
    oracle: bool = True
    replacements: tuple[str, ...] = REPLACEMENTS
    replacement_bases: tuple[str, ...] = ("SimplePolicyTransfer", "NewReward")
    ucb_c: float = 1.0
    ucb_interval_steps: int = 96
    gt_protocol: str = "all-zones"
    selection: Mapping[str, Any] = field(default_factory=dict)
    seed: int = 0
    first_day: int | str = 1

    def __post_init__(self) -> None:
        unknown = [a for a in self.approaches if a not in APPROACHES]
        unknown += [r for r in self.replacements if r not in REPLACEMENTS]
        unknown += [b for b in self.replacement_bases if b not in ("SimplePolicyTransfer", "NewReward")]
        if unknown:
            raise ValueError(f"unknown approaches {unknown}")
        if self.log_days < 1 or (self.eval_days is not None and self.eval_days < 1) or self.top_k < 1:
            raise ValueError("log_days, eval_days and top_k must be >= 1")

    def eval_periods(self) -> list[tuple[str, int]]:
        return month_periods(self.eval_months, self.eval_days, self.first_day)

    def log_periods(self) -> list[tuple[str, int]]:
        return month_periods(self.log_months, self.log_days, self.first_day)

    def reductions(self) -> list[str]:
        """What this budget reduces compared with the thesis's study, in words."""
        out = []
        if tuple(self.log_months) != tuple(range(1, 13)):
            out.append(f"logs from months {list(self.log_months)} only (thesis: every month)")
        if self.log_days != 15:
            out.append(f"{self.log_days} day(s) of logs per month (thesis: 15)")
        if tuple(self.eval_months) != tuple(range(1, 13)) or self.eval_days is not None:
            start = "from the first Monday" if self.first_day == "monday" else f"from day {self.first_day}"
            days = "whole months" if self.eval_days is None else f"{self.eval_days} day(s) of each {start}"
            out.append(f"'annual' energy over months {list(self.eval_months)}, {days} (thesis: the full year)")
        if self.n_policies is not None:
            how = "a seeded sample" if self.sample_policies else "the first"
            out.append(f"{how} of {self.n_policies} library policies (thesis: the whole library)")
        if self.gt_protocol == "all-zones":
            out.append("ground truth by the all-zones protocol (thesis: one-zone)")
        return out


@dataclass(frozen=True)
class Chain:
    """One approach for one log month (a Ray task)."""

    key: str
    approach: str
    oracle: bool
    log_month: int | None
    mode: str  # "default" | "fixed" | "transfer" | "rotation" | "ensemble-mean" | "ensemble-median" | "ucb" | "guarded"
    spec: Any
    library: Any  # PolicyLibrary, or a Ray ObjectRef to one
    periods: tuple[tuple[str, int], ...]
    reward: str = "heating"
    selection_options: Mapping[str, Any] = field(default_factory=dict)
    initial: Selection | Assignment | None = None  # the first selection, or an assignment (Best GT)
    truths: tuple[pd.DataFrame, ...] | None = None  # per period (rotation oracle)
    annual_truth: pd.DataFrame | None = None
    top_k: int = 5
    ucb_c: float = 1.0
    ucb_interval_steps: int = 96
    guard_period: tuple[str, int] | None = None  # "guarded": the period the guard simulates (the logs' own)

    def config(self) -> dict[str, Any]:
        """What identifies the chain's result (stored with its run; equal configs are not run twice)."""
        return {
            "approach": self.approach,
            "oracle": self.oracle,
            "log_month": self.log_month,
            "mode": self.mode,
            "building": self.spec.key,
            "periods": [list(p) for p in self.periods],
            "reward": self.reward,
            "selection_options": dict(self.selection_options),
            "initial": self.initial.assignment() if self.initial is not None else None,
            "top_k": self.top_k,
            "ucb": [self.ucb_c, self.ucb_interval_steps] if self.mode == "ucb" else None,
            **({"guard": [list(self.guard_period), GUARD_OBJECTIVE]} if self.mode == "guarded" else {}),
            "policies": sorted(_library_ids(self.library)) if not _is_ref(self.library) else None,
        }


def _is_ref(x) -> bool:
    try:
        import ray

        return isinstance(x, ray.ObjectRef)
    except ImportError:  # pragma: no cover
        return False


def _resolve(x):
    if _is_ref(x):
        import ray

        return ray.get(x)
    return x


def _library_ids(library) -> list[str]:
    return list(library.ids)


def _top_k(selection: Selection, k: int) -> dict[str, list[tuple[str, float]]]:
    """Per zone, the ``(policy_id, score)`` of the selection's top-k (its pick alone when it has no top-k)."""
    out = {}
    for zone, entry in selection.zones.items():
        lst = [(t.policy_id, t.score) for t in entry.top_k[:k]]
        out[zone] = lst or [(entry.policy_id, entry.score)]
    return out


def _simulate_periods(spec, controller, periods) -> list[Any]:
    from bsel.sim import PatchOptions, build_runner

    results = []
    for start, days in periods:
        with tempfile.TemporaryDirectory(prefix="bsel-model-") as work_dir:
            res = build_runner(spec, PatchOptions(start=start, days=int(days)), work_dir).run(controller)
        results.append(dataclasses.replace(res, records=res.records.iloc[0:0]))
    return results


def _guarded_assignment(chain: Chain, library, zones: list[str]) -> tuple[Assignment, dict[str, Any]]:
    """The guard over the logs' own period (what an engineer can simulate before deploying): the selection's
    assignment and the default simulated there, then :func:`bsel.validation.guard.guard_assignment` judged by
    :data:`GUARD_OBJECTIVE`, in this process. Returns the guarded assignment and what the guard decided."""
    from bsel.validation.candidates import simulate_candidates
    from bsel.validation.guard import guard_assignment

    start, days = chain.guard_period
    picked = Assignment(chain.initial.assignment())
    base = simulate_candidates(
        chain.spec,
        start,
        int(days),
        assignments={"default": Assignment({z: None for z in zones}), "selected": picked},
        library=library,
        workers=0,
    )
    guard = guard_assignment(
        chain.spec,
        library,
        picked,
        dict(base["default"].kpis),
        dict(base["selected"].kpis),
        start,
        int(days),
        objective=GUARD_OBJECTIVE,
        workers=0,
    )
    decided = {
        "period": [start, int(days)],
        "choice": guard.choice,
        "zones_reverted": len(guard.reverted),
        "zones_kept": sum(p is not None for p in guard.assignment.values()),
        "runs": guard.runs + 2,
    }
    return Assignment(guard.assignment), decided


def run_chain(chain: Chain) -> dict[str, Any]:
    """Simulate one chain; returns ``{"key", "kpis" (summed), "period_kpis" [dict], "assignments", "extra"}``."""
    import torch

    from bsel.selection import SelectionConfig
    from bsel.validation.controllers import EnsembleController, UCBController

    torch.set_num_threads(1)
    library = _resolve(chain.library)
    periods = [tuple(p) for p in chain.periods]
    extra: dict[str, Any] = {}
    zones = list(chain.spec.load().zone_names)
    if chain.mode in ("default", "fixed", "transfer", "rotation"):
        if chain.mode == "default":
            results = _simulate_periods(chain.spec, None, periods)
            assignments = [{z: None for z in zones}] * len(periods)
        else:
            pick = None
            if chain.oracle:
                truth = chain.truths if chain.mode == "rotation" else chain.annual_truth
                pick = oracle_pick(truth, chain.top_k)
            config = SelectionConfig.from_dict(
                {**dict(chain.selection_options), "reward": chain.reward, "top_k": chain.top_k}
            )
            rot = rotate_policies(
                chain.spec,
                library,
                periods=periods,
                initial=chain.initial,
                config=config,
                pick=pick,
                rotate=chain.mode == "rotation",
            )
            results, assignments = rot.results, rot.assignments
    elif chain.mode == "guarded":
        guarded, extra["guard"] = _guarded_assignment(chain, library, zones)
        config = SelectionConfig.from_dict(
            {**dict(chain.selection_options), "reward": chain.reward, "top_k": chain.top_k}
        )
        rot = rotate_policies(chain.spec, library, periods=periods, initial=guarded, config=config, rotate=False)
        results, assignments = rot.results, rot.assignments
    else:
        top = _top_k(chain.initial, chain.top_k)
        index_of = {pid: i for i, pid in enumerate(library.ids)}
        members = [[index_of[p] for p, _ in top.get(z, []) if p in index_of] for z in zones]
        if chain.mode.startswith("ensemble"):
            controller = EnsembleController(library, members, reduce=chain.mode.split("-", 1)[1])
        elif chain.mode == "ucb":
            priors = [[(s if s is not None else np.nan) for p, s in top.get(z, []) if p in index_of] for z in zones]
            controller = UCBController(
                library,
                members,
                c=chain.ucb_c,
                interval_steps=chain.ucb_interval_steps,
                reward=chain.reward,
                priors=[pr if pr else None for pr in priors],
            )
        else:
            raise ValueError(f"unknown chain mode {chain.mode!r}")
        results = _simulate_periods(chain.spec, controller, periods)
        assignments = [{z: [library.ids[i] for i in m] for z, m in zip(zones, members, strict=True)}] * len(periods)
        if chain.mode == "ucb":
            extra["ucb_best"] = dict(zip(zones, controller.best_policy_ids(), strict=True))
            extra["ucb_pulls"] = {zones[z]: b.counts_.tolist() for z, b in enumerate(controller.bandits) if b}
    period_kpis = [{"start": s, "days": int(d), **r.kpis.to_dict()} for (s, d), r in zip(periods, results, strict=True)]
    zone_kpis = pd.concat([r.zone_kpis for r in results], ignore_index=True)
    zone_sum = (
        zone_kpis.groupby("zone", sort=False)[["reheat_kwh", "cooling_kwh", "discomfort_kh", "hours_outside_1k"]]
        .sum()
        .reset_index()
    )
    return {
        "key": chain.key,
        "kpis": sum_kpis([r.kpis.to_dict() for r in results]),
        "period_kpis": period_kpis,
        "zone_kpis": zone_sum,
        "assignments": assignments,
        "extra": extra,
    }


def select_task(item: tuple) -> Selection:
    """A Ray task: the selection of ``(library, logs, SelectionConfig options, zones, building)`` (``zones``
    ``None``: all), without its in-memory parts (clustering, raw estimator results: light to send back)."""
    import torch

    from bsel.selection import SelectionConfig, select

    torch.set_num_threads(1)
    library, logs, options, zones, building = item
    config = SelectionConfig.from_dict(dict(options))
    return Selection.from_dict(select(_resolve(library), logs, config, zones=zones, building=building).to_dict())


@dataclass
class SeasonalityResult:
    """Outcome of :func:`seasonality_study`.

    Attributes
    ----------
    rows : one row per chain: ``approach, oracle, log_month, total_kwh, hvac_electricity_kwh, gas_kwh,
        discomfort_kh, hours_outside_1k, reheat_kwh, cooling_kwh`` (summed over the evaluated periods).
    summary : per ``approach, oracle``: mean, std, min, max of ``total_kwh`` over log months and the mean's
        change against ``Default`` (see :func:`summarize`).
    budget : the budget used.
    periods : the evaluated periods.
    n_policies : policies considered.
    wall_s : wall-clock seconds.
    chains : the raw chain outputs (per-period KPIs, assignments, UCB details).
    """

    rows: pd.DataFrame
    summary: pd.DataFrame
    budget: SeasonalityBudget
    periods: list[tuple[str, int]]
    n_policies: int
    wall_s: float
    chains: list[dict[str, Any]] = field(default_factory=list)


def summarize(rows: pd.DataFrame, energy: str = "total_kwh") -> pd.DataFrame:
    """Per (approach, oracle): mean, std (ddof 1; 0 for a single log month), min, max of the annual energy over
    log months, and ``change_vs_default`` of the mean."""
    g = rows.groupby(["approach", "oracle"], sort=False)[energy]
    out = g.agg(["mean", "std", "min", "max", "count"]).reset_index()
    out["std"] = out["std"].fillna(0.0)
    default = rows.loc[rows["approach"] == "Default", energy]
    ref = float(default.mean()) if len(default) else np.nan
    out["change_vs_default"] = (out["mean"] - ref) / ref if ref else np.nan
    return out


def seasonality_study(
    spec,
    library,
    budget: SeasonalityBudget | None = None,
    *,
    store=None,
    workers: int | None = 2,
    ray_address: str | None = None,
    progress: bool = True,
) -> SeasonalityResult:
    """Run the (budgeted) seasonality study on one building; see the module docstring.

    Parameters
    ----------
    spec : the building.
    library : the :class:`~bsel.policies.PolicyLibrary`.
    budget : what to run (:class:`SeasonalityBudget`).
    store : :class:`~bsel.store.ResultsStore` for ground truth (resumable) and the chain runs.
    workers, ray_address : Ray (``workers=0``: everything in this process).
    progress : tqdm bars.
    """
    budget = budget or SeasonalityBudget()
    t0 = time.perf_counter()
    building = building_name(spec)
    idx = pick_policies(library, budget.n_policies, sample=budget.sample_policies, seed=budget.seed)
    lib = library_subset(library, idx) if len(idx) < len(library.ids) else library
    periods = budget.eval_periods()
    use_ray = not (workers == 0 and ray_address is None)
    session = ray_session(workers, ray_address) if use_ray else contextlib.nullcontext()
    with session:
        # 1. ground truth of every evaluated period (resumable), summed into the annual value
        truths = []
        for start, days in periods:  # needed by the oracle and by Best GT
            res = ground_truth(
                spec,
                lib,
                start,
                days,
                budget.gt_protocol,
                "heating",
                workers=workers,
                store=store,
                ray_address=ray_address,
                progress=progress,
            )
            truths.append(res.values[["policy_id", "zone", "value"]])
        annual = pd.concat(truths).groupby(["policy_id", "zone"], as_index=False)["value"].sum()
        # 2. logs of the default controller from each log month
        log_tasks = [
            SimTask(key=f"logs-{m:02d}", spec=spec, start=start, days=days, keep_records=True)
            for m, (start, days) in zip(budget.log_months, budget.log_periods(), strict=True)
        ]
        logs = {}
        for task, out in execute(
            simulate_task, log_tasks, workers=workers, ray_address=ray_address, progress=progress, desc="logs"
        ):
            logs[int(task.key[-2:])] = records_to_logs(out.records, source=f"default {task.start} +{task.days}d")
        lib_ref = lib
        if use_ray:
            import ray

            lib_ref = ray.put(lib)
        # 3. the initial selections, one per (log month, reward)
        options = {**dict(budget.selection), "top_k": budget.top_k, "seed": budget.seed}
        wanted_rewards = sorted(
            {_REWARD[a] for a in budget.approaches}
            | {_REWARD[b] for b in budget.replacement_bases if budget.replacements}
        )
        sel_items = [
            (lib_ref, logs[m], {**options, "reward": r}, None, building)
            for m in budget.log_months
            for r in wanted_rewards
        ]
        selections = {}
        for item, sel in execute(
            select_task, sel_items, workers=workers, ray_address=ray_address, progress=progress, desc="selections"
        ):
            month = int(item[1].start.month)
            selections[(month, item[2]["reward"])] = sel
        # 4. the chains
        log_period = dict(zip(budget.log_months, budget.log_periods(), strict=True))
        chains = []
        common = {
            "spec": spec,
            "library": lib_ref,
            "periods": tuple(periods),
            "top_k": budget.top_k,
            "selection_options": {k: v for k, v in options.items() if k not in ("reward", "top_k")},
        }
        chains.append(Chain(key="Default", approach="Default", oracle=False, log_month=None, mode="default", **common))
        if not annual.empty:
            chains.append(
                Chain(
                    key="Best GT",
                    approach="Best GT",
                    oracle=False,
                    log_month=None,
                    mode="fixed",
                    initial=Assignment(best_assignment(annual)),
                    **common,
                )
            )
        for m in budget.log_months:
            for approach in budget.approaches:
                reward = _REWARD[approach]
                mode = "rotation" if approach.startswith("PolicyRotation") else "transfer"
                for oracle in (False, True) if budget.oracle else (False,):
                    chains.append(
                        Chain(
                            key=f"{approach}{'+oracle' if oracle else ''} m{m:02d}",
                            approach=approach,
                            oracle=oracle,
                            log_month=m,
                            mode=mode,
                            reward=reward,
                            initial=selections[(m, reward)],
                            truths=tuple(truths) if truths else None,
                            annual_truth=annual,
                            **common,
                        )
                    )
            for base in budget.replacement_bases:
                for rep in budget.replacements:
                    mode = _REPLACEMENT_MODE[rep]
                    chains.append(
                        Chain(
                            key=f"{rep}({base}) m{m:02d}",
                            approach=f"{rep} ({base})",
                            oracle=False,
                            log_month=m,
                            mode=mode,
                            reward=_REWARD[base],
                            initial=selections[(m, _REWARD[base])],
                            ucb_c=budget.ucb_c,
                            ucb_interval_steps=budget.ucb_interval_steps,
                            guard_period=log_period[m] if mode == "guarded" else None,
                            **common,
                        )
                    )
        outputs = _run_chains(chains, store, building, lib, workers, ray_address, progress)
    rows = []
    for chain in chains:
        out = outputs[chain.key]
        k = out["kpis"]
        rows.append(
            {
                "approach": chain.approach,
                "oracle": chain.oracle,
                "log_month": chain.log_month,
                **{
                    c: k.get(c)
                    for c in (
                        "total_kwh",
                        "hvac_electricity_kwh",
                        "gas_kwh",
                        "discomfort_kh",
                        "hours_outside_1k",
                        "reheat_kwh",
                        "cooling_kwh",
                    )
                },
            }
        )
    frame = pd.DataFrame(rows)
    return SeasonalityResult(
        rows=frame,
        summary=summarize(frame),
        budget=budget,
        periods=periods,
        n_policies=len(lib.ids),
        wall_s=time.perf_counter() - t0,
        chains=[outputs[c.key] for c in chains],
    )


def _chain_hash(chain: Chain, lib) -> str:
    """What a stored chain is reused by: its config and the library's (policy id, content digest) pairs, so that
    a retrained library (same ids, new weights) never reuses the old weights' chains."""
    cfg = chain.config()
    cfg["policies"] = sorted(zip(lib.ids, lib.policy_digests, strict=True))
    return hashlib.sha256(json.dumps(cfg, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _run_chains(chains, store, building, lib, workers, ray_address, progress) -> dict[str, dict[str, Any]]:
    """Run the chains not already stored; stored ones are read back (their summed KPIs)."""
    outputs: dict[str, dict[str, Any]] = {}
    todo = []
    stored: dict[str, str] = {}
    if store is not None:
        runs = store.list_runs(kind="seasonality", building=building, status="done")
        for run_id, cfg in zip(runs["run_id"], runs["config_json"], strict=True):
            h = json.loads(cfg).get("chain_hash")
            if h:
                stored.setdefault(h, run_id)
    hashes = {c.key: _chain_hash(c, lib) for c in chains}
    for chain in chains:
        run_id = stored.get(hashes[chain.key])
        if run_id is not None:
            kpis = store.kpis(run_id).iloc[0].to_dict()
            outputs[chain.key] = {
                "key": chain.key,
                "kpis": kpis,
                "period_kpis": [],
                "assignments": [],
                "extra": {"from_store": run_id},
            }
        else:
            todo.append(chain)

    def on_submit(chain):
        if store is None:
            return None
        cfg = {**chain.config(), "policies": None, "chain_hash": hashes[chain.key]}
        return store.start_run("seasonality", building, chain.approach, cfg, label=chain.key)

    def on_done(chain, out, run_id):
        outputs[chain.key] = out
        if store is not None:
            from bsel.validation import zone_frame_from_kpis

            known = {k: v for k, v in out["kpis"].items() if k in _kpi_columns()}
            store.finish_run(run_id, known, zone_frame_from_kpis(out["zone_kpis"]), None)

    execute(
        run_chain,
        todo,
        workers=workers,
        ray_address=ray_address,
        on_submit=on_submit,
        on_done=on_done,
        on_error=fail_stored_run(store),
        progress=progress,
        desc="seasonality chains",
    )
    return outputs


def _kpi_columns() -> tuple[str, ...]:
    from bsel.store.schema import KPI_COLUMNS

    return KPI_COLUMNS


def chains_frame(result: SeasonalityResult) -> pd.DataFrame:
    """Per chain and evaluated period: ``key, start, days`` and the period's KPIs (chains read back from the
    store have no per-period rows)."""
    rows = []
    for out in result.chains:
        for p in out.get("period_kpis", []):
            rows.append({"key": out["key"], **p})
    return pd.DataFrame(rows)
