"""The thesis reproduction, regenerated under a compute budget: ``docs/THESIS_RESULTS.md`` with PNG figures and
CSVs beside it.

:func:`run_thesis_experiments` runs, as far as the budget allows,

1. *Headroom* (:mod:`bsel.experiments.headroom`): per target building and month, the building's controller, the
   best fixed fraction, Best GT, the GK -> SNIP* pick and the guarded pick, by the objective ``site``.
2. *Ranking against exploration* (:mod:`bsel.experiments.exploration`, thesis Figure 4.2 at band 0): every OPE
   method ranks the policies on logs with more or less exploration; Spearman and Regret@k against ground truth.
3. *Transfer at episode 0* (Figures 4.3-4.5): the two-step selections GK-SNIP*, GK-GK and SNIP*-SNIP*, Best GT and
   the guarded pick, for the objective ``site`` and the thesis reward 3.1 side by side, judged by the meter.
4. *Retraining* (:mod:`bsel.experiments.retraining`): fine-tuned transfer against MARL, SARL, WS-MA and WS-SA.
5. *Seasonality* (Figure 5.6): :func:`bsel.experiments.seasonality.seasonality_study` on B_Denver.
6. *Cost*: the wall time and simulations of each part on this machine.

and writes ``THESIS_RESULTS.md`` (every number in it comes from this run, from the results store it resumes from, or,
marked as such, from the thesis text), CSV tables and the figures. Nothing in the file is written by hand: rerun
the command to refresh it. The simulations and the ground truth are kept in the results store and found again by
what they simulated (:mod:`bsel.experiments.study_runs`), the retraining runs in their folders, so an interrupted
run continues where it stopped.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import os
import platform
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bsel.experiments import figures
from bsel.experiments.exploration import exploration_markdown, exploration_part
from bsel.experiments.ground_truth import best_assignment, library_subset, pick_policies
from bsel.experiments.headroom import carrier_columns, headroom_markdown, headroom_part, judgement
from bsel.experiments.quoted import THESIS_RANKING, THESIS_SEASONALITY_MWH, THESIS_SOURCE, THESIS_TRANSFER_MWH
from bsel.experiments.retraining import retraining_markdown, retraining_part
from bsel.experiments.seasonality import SeasonalityBudget, seasonality_study
from bsel.experiments.study import StudyContext
from bsel.markdown import markdown_table, percent
from bsel.objective import get_objective
from bsel.ope.methods import METHOD_LABELS
from bsel.parallel import ray_session
from bsel.provenance import code_version
from bsel.selection import Assignment
from bsel.store.schema import KPI_COLUMNS

__all__ = [
    "BUDGETS",
    "PARTS",
    "ThesisBudget",
    "cost_markdown",
    "header_markdown",
    "run_thesis_experiments",
    "seasonality_markdown",
    "SEASONALITY_BUILDING",
    "resolve_budget",
    "seasonality_budget",
    "seasonality_part",
    "study_library",
    "seasonality_table",
    "transfer_markdown",
    "transfer_part",
    "transfer_table",
]

#: The parts of the document, in order (the cost section is always written).
PARTS: tuple[str, ...] = ("headroom", "ranking", "transfer", "retraining", "seasonality")
#: The two-step method pairs of the transfer part (the step-3 method for the clusters, the step-5 method in the top
#: cluster).
PAIRS: tuple[tuple[str, str], ...] = (("gk", "snip"), ("gk", "gk"), ("snip", "snip"))
#: The one retraining method list (:data:`bsel.policies.finetune.METHODS` in the document's order).
RETRAINING_METHODS: tuple[str, ...] = ("transfer", "marl", "ws-ma", "sarl", "ws-sa")


@dataclass(frozen=True)
class ThesisBudget:
    """How much of the study to run.

    Attributes
    ----------
    name : the preset's name (recorded in THESIS_RESULTS.md).
    n_policies, sample_policies : library policies used throughout (``None``: all); a seeded sample (else the
        first N).
    gt_protocol : ground-truth protocol (thesis: ``"one-zone"``).
    log_start, log_days : the logs every selection reads (the day of month is used for every month).
    eval_start, eval_days : the period of the ground truth and of the transfer runs (thesis: January); the
        headroom months use the same day of month and length.
    headroom_buildings, headroom_months : part 1.
    ranking_buildings, ranking_methods, ranking_objectives, explore_bands : part 2 (band 0: the building's own
        controller).
    one_zone_policies, one_zone_zones : part 2's protocol comparison on the first ranking building (0: skip).
    transfer_buildings, transfer_objectives : part 3.
    retraining_buildings, retraining_methods, retraining_seeds, retraining_episodes, retraining_start,
        retraining_days : part 4 (the episode is ``retraining_start + retraining_days``).
    zones : restrict selection and ground truth to these zones (``None``: all).
    selection : keyword options of :class:`bsel.selection.SelectionConfig` for every selection (the objective
        and the methods are set per part).
    seasonality : the seasonality budget (``None``: skip part 5).
    seed : the one seed (policy sample, exploration noise, selections).
    """

    name: str = "small"
    n_policies: int | None = 24
    sample_policies: bool = True
    gt_protocol: str = "all-zones"
    log_start: str = "01-01"
    log_days: int = 15
    eval_start: str = "01-01"
    eval_days: int = 31
    headroom_buildings: tuple[str, ...] = ("B_Denver", "B_SF", "C")
    headroom_months: tuple[int, ...] = (1, 7)
    ranking_buildings: tuple[str, ...] = ("B_Denver", "B_SF")
    ranking_methods: tuple[str, ...] = ("ipw", "snipw", "gk", "gn", "snip")
    ranking_objectives: tuple[str, ...] = ("heating", "site")
    explore_bands: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2)
    one_zone_policies: int = 8
    one_zone_zones: int = 3
    transfer_buildings: tuple[str, ...] = ("B_Denver", "B_SF", "C")
    transfer_objectives: tuple[str, ...] = ("site", "heating")
    retraining_buildings: tuple[str, ...] = ("B_Denver", "B_SF")
    retraining_methods: tuple[str, ...] = RETRAINING_METHODS
    retraining_seeds: int = 2
    retraining_episodes: int = 10
    retraining_start: str = "01-02"
    retraining_days: int = 7
    zones: tuple[str, ...] | None = None
    selection: Mapping[str, Any] = field(default_factory=lambda: {"n_bootstrap": 0})
    seasonality: SeasonalityBudget | None = None
    seed: int = 0

    def reductions(self) -> list[str]:
        """What this budget runs less of than the thesis, one sentence each."""
        out = []
        if self.n_policies is not None:
            how = "a seeded sample" if self.sample_policies else "the first"
            out.append(f"{how} of {self.n_policies} library policies everywhere (thesis: the whole library)")
        if self.gt_protocol != "one-zone":
            out.append(
                f"ground truth by the {self.gt_protocol} protocol (thesis: one-zone, policies x zones runs; "
                "part 2 compares the two on a subset)"
            )
        if (self.eval_start, self.eval_days) != ("01-01", 31):
            out.append(f"evaluation period {self.eval_start} + {self.eval_days} d (thesis: January)")
        if self.log_days != 15:
            out.append(f"{self.log_days} days of logs (thesis: 15)")
        if self.zones is not None:
            out.append(f"zones {list(self.zones)} only")
        out.append(
            f"retraining: {self.retraining_episodes} episodes of {self.retraining_days} days, "
            f"{self.retraining_seeds} seed(s) (thesis: 500 episodes); no DomainAdaptation"
        )
        return out


def _seasonality(name: str) -> SeasonalityBudget | None:
    if name == "tiny":
        return SeasonalityBudget(
            log_months=(1,),
            log_days=1,
            eval_months=(1,),
            eval_days=1,
            first_day="monday",
            top_k=2,
            approaches=("SimplePolicyTransfer",),
            replacements=("Ensemble-mean", "Guard"),
            replacement_bases=("SimplePolicyTransfer",),
            selection={"n_bootstrap": 0, "reward": "heating"},
            ucb_interval_steps=24,
        )
    if name == "small":
        return SeasonalityBudget(
            log_months=(1, 7),
            log_days=7,
            eval_months=(1, 4, 7, 10),
            eval_days=2,
            first_day="monday",
            selection={"n_bootstrap": 0, "reward": "heating"},
        )
    if name == "medium":
        return SeasonalityBudget(
            log_days=15, eval_days=7, first_day="monday", selection={"n_bootstrap": 0, "reward": "heating"}
        )
    return SeasonalityBudget(selection={"n_bootstrap": 0, "reward": "heating"})


#: Budget presets: ``tiny`` (a smoke test, minutes), ``small`` (this project's figures on a 2-core machine; how
#: long it took is in docs/ARTEFACTS.md), ``medium`` and ``full`` (the thesis's scale: far beyond a laptop).
BUDGETS: dict[str, ThesisBudget] = {
    "tiny": ThesisBudget(
        name="tiny",
        n_policies=4,
        log_start="01-02",
        log_days=2,
        eval_start="01-03",
        eval_days=1,
        headroom_buildings=("B_Denver",),
        headroom_months=(1,),
        ranking_buildings=("B_Denver",),
        ranking_methods=("ipw", "gk", "snip"),
        explore_bands=(0.0, 0.1),
        one_zone_policies=2,
        one_zone_zones=2,
        transfer_buildings=("B_Denver",),
        retraining_buildings=("B_Denver",),
        retraining_methods=("transfer", "sarl"),
        retraining_seeds=1,
        retraining_episodes=2,
        retraining_start="01-03",
        retraining_days=1,
        selection={"n_bootstrap": 0, "k_clusters": 2},
        seasonality=_seasonality("tiny"),
    ),
    "small": ThesisBudget(name="small", n_policies=24, seasonality=_seasonality("small")),
    "medium": ThesisBudget(
        name="medium",
        n_policies=120,
        retraining_seeds=3,
        retraining_episodes=30,
        retraining_days=31,
        retraining_start="01-01",
        seasonality=_seasonality("medium"),
    ),
    "full": ThesisBudget(
        name="full",
        n_policies=None,
        gt_protocol="one-zone",
        retraining_seeds=5,
        retraining_episodes=500,
        retraining_days=31,
        retraining_start="01-01",
        seasonality=_seasonality("full"),
    ),
}


def study_library(library, budget: ThesisBudget):
    """The policies every part of the study uses: ``budget.n_policies`` of ``library`` (a seeded sample or the
    first N, :func:`~bsel.experiments.ground_truth.pick_policies`), or the whole library."""
    idx = pick_policies(library, budget.n_policies, sample=budget.sample_policies, seed=budget.seed)
    return library_subset(library, idx) if len(idx) < len(library.ids) else library


def resolve_budget(budget: ThesisBudget | str, overrides: Mapping[str, Any] | None = None) -> ThesisBudget:
    """A preset of :data:`BUDGETS` by name (or a :class:`ThesisBudget`), with ``overrides`` replacing fields;
    ``ValueError`` names an unknown preset."""
    if isinstance(budget, str):
        if budget not in BUDGETS:
            raise ValueError(f"budget must be one of {sorted(BUDGETS)} or a ThesisBudget, got {budget!r}")
        budget = BUDGETS[budget]
    if overrides:
        budget = dataclasses.replace(budget, **dict(overrides))
    return budget


# ------------------------------------------------------------------------------------------------ tables


def _md_table(frame: pd.DataFrame, floatfmt: str = ".3f") -> str:
    """The document's tables: :func:`bsel.markdown.markdown_table` with empty cells for missing values and
    yes / no for booleans."""
    return markdown_table(frame, floatfmt, missing="", booleans=("yes", "no"))


# ------------------------------------------------------------------------------------------------ part 2: thesis


def thesis_ranking_table(part) -> pd.DataFrame:
    """Part 2's row of the thesis's setting (B_Denver, the building's own logs, reward 3.1) next to the means the
    thesis states (its Figure 4.2)."""
    t = part.table
    t = t[(t["building"] == "B_Denver") & (t["band"] == 0.0) & (t["objective"] == "heating")]
    return pd.DataFrame(
        {
            "method": t["label"],
            "Spearman mean": t["spearman"],
            "thesis Spearman mean": [THESIS_RANKING["spearman"].get(m, np.nan) for m in t["label"]],
            "Regret@5 mean": t["regret@5"],
            "thesis Regret@5 mean": [THESIS_RANKING["regret@5"].get(m, np.nan) for m in t["label"]],
        }
    )


# ------------------------------------------------------------------------------------------------ part 3: transfer


def transfer_part(ctx: StudyContext) -> pd.DataFrame:
    """Part 3: per transfer building, the default, the selections of :data:`PAIRS`, Best GT and the guarded
    GK-SNIP* pick for every objective of the budget, over the evaluation period. One row per (building,
    objective, controller): the KPIs, ``change_total_kwh``, ``change_discomfort_kh``, ``objective_cost`` (site)
    and ``improvement``, all judged by the objective ``site`` (what the building spends, and comfort)."""
    budget = ctx.budget
    start, days = budget.eval_start, budget.eval_days
    requests = [
        ((b, budget.log_start, budget.log_days, 0.0), o, a, bb)
        for b in budget.transfer_buildings
        for o in budget.transfer_objectives
        for a, bb in PAIRS
    ]
    selections = ctx.selections(requests)
    site = get_objective("site")
    rows = []
    for b in budget.transfer_buildings:
        spec = ctx.spec(b)
        log_key = (b, budget.log_start, budget.log_days, 0.0)
        candidates: dict[str, Assignment] = {"Default": Assignment()}
        for o in budget.transfer_objectives:
            for a, bb in PAIRS:
                label = f"{METHOD_LABELS[a]}-{METHOD_LABELS[bb]}"
                candidates[f"{label}|{o}"] = Assignment(selections[(log_key, o, a, bb)].assignment())
            candidates[f"Best GT|{o}"] = Assignment(best_assignment(ctx.truth(b, start, days, o)))
        kpis = ctx.runs.kpis(spec, start, days, candidates)
        shown: list[tuple[str, str, dict, str]] = [("-", "Default", kpis["Default"], "")]
        for o in budget.transfer_objectives:
            for key in candidates:
                if key.endswith(f"|{o}"):
                    shown.append((o, key.split("|")[0], kpis[key], ""))
            decision = ctx.runs.guard(
                spec, start, days, candidates[f"GK-SNIP*|{o}"], o,
                default_kpis=kpis["Default"], selected_kpis=kpis[f"GK-SNIP*|{o}"],
            )  # fmt: skip
            kept = sum(p is not None for p in decision["assignment"].values())
            detail = f"{decision['choice']}: {kept} of {len(decision['assignment'])} zones"
            shown.append((o, "GK-SNIP* guarded", decision["kpis"], detail))
        for objective, controller, values, detail in shown:
            rows.append(
                {
                    **{k: values.get(k) for k in KPI_COLUMNS if k != "energy_accounting"},
                    "building": b,
                    "period": f"{start} + {days} d",
                    "objective": objective,
                    "controller": controller,
                    "detail": detail,
                    **judgement(kpis["Default"], values, site, is_default=controller == "Default"),
                }
            )
    return pd.DataFrame(rows)


def transfer_table(transfer: pd.DataFrame) -> pd.DataFrame:
    """Part 3's rows in MWh, with the thesis's episode-0 numbers beside the rows of its reward (3.1)."""
    carriers = carrier_columns(transfer)
    rows = []
    for r in transfer.to_dict("records"):
        th = THESIS_TRANSFER_MWH.get(r["building"], {})
        ref = th.get("Default")
        tv = th.get(r["controller"]) if r["objective"] in ("heating", "-") else None
        rows.append(
            {
                "building": r["building"],
                "selected for": r["objective"],
                "controller": r["controller"] + (f" ({r['detail']})" if r["detail"] else ""),
                **{col: r[k] / 1000 for k, col in carriers.items()},
                "total (MWh)": r["total_kwh"] / 1000,
                "vs Default": percent(r["change_total_kwh"]),
                "discomfort (K*h per zone)": r["discomfort_kh"],
                "saves, comfort kept": r["improvement"],
                "thesis (MWh)": tv if tv is not None else np.nan,
                "thesis vs Default": percent((tv - ref) / ref) if tv is not None and ref else "",
            }
        )
    return pd.DataFrame(rows)


def transfer_markdown(budget: ThesisBudget, table: pd.DataFrame) -> str:
    """Section 3 of THESIS_RESULTS.md."""
    return "\n".join(
        [
            "## 3. Transfer at episode 0: GK-SNIP*, GK-GK, SNIP*-SNIP*, Best GT and the guarded pick "
            "(thesis Figures 4.3-4.5)",
            "",
            "Two-step selections (the step-3 method for the clusters, the step-5 method within the top cluster) from "
            f"{budget.log_days} days of the building's own logs from {budget.log_start}, simulated over "
            f"{budget.eval_start} + {budget.eval_days} d next to the building's own controller. Each is made for "
            "the objective `site` (what the building spends, every carrier, plus comfort) and for the thesis's "
            "reward 3.1 (`heating`: the zone's reheat alone); Best GT is per zone the best policy of the ground "
            "truth under the same objective, and the guard judges by it. Every row is judged at the meter: total "
            "HVAC energy of every end use and carrier, plant included; *saves, comfort kept* is the verdict by "
            "the objective `site` (energy saved, discomfort within 5 %). The thesis's numbers are its "
            "episode-0 monthly HVAC energies for its reward. They differ from ours in the accounting: the thesis "
            "counted the zones' reheat-centred energy, we count the whole HVAC meter, where lower flows that "
            "cut reheat can raise the air handler's heating and the fans' share. Compare the relative changes, "
            "not the MWh.",
            "",
            _md_table(table),
            "",
            "![transfer](results_transfer.png)",
            "",
            "Per row, every KPI: `results_transfer.csv`.",
        ]
    )


# ------------------------------------------------------------------------------------------------ part 5: seasonality


#: The building of part 5.
SEASONALITY_BUILDING = "B_Denver"


def seasonality_budget(budget: ThesisBudget) -> SeasonalityBudget:
    """Part 5's budget under ``budget``: its seasonality preset with the budget's selection options and seed, on
    the study's policies (:func:`study_library`; hence ``n_policies=None``). ``ValueError`` when the budget has
    no seasonality part."""
    if budget.seasonality is None:
        raise ValueError(f"budget {budget.name!r} has no seasonality part")
    return dataclasses.replace(
        budget.seasonality,
        n_policies=None,  # the study's subset is used as the library
        selection={**dict(budget.seasonality.selection), **dict(budget.selection)},
        seed=budget.seed,
    )


def seasonality_part(ctx: StudyContext) -> tuple[Any, SeasonalityBudget]:
    """The seasonality study on :data:`SEASONALITY_BUILDING` with the run's library subset; ``(SeasonalityResult,
    its budget)``."""
    from bsel.buildings import get_building

    sb = seasonality_budget(ctx.budget)
    res = seasonality_study(
        get_building(SEASONALITY_BUILDING),
        ctx.lib,
        sb,
        store=ctx.store,
        workers=ctx.workers,
        ray_address=ctx.ray_address,
        progress=ctx.progress,
    )
    return res, sb


def seasonality_table(summary: pd.DataFrame) -> pd.DataFrame:
    """The seasonality summary in MWh next to the thesis's Figure 5.6 numbers (section 3's table)."""
    th_default = THESIS_SEASONALITY_MWH[("Default", False)][0]
    rows = []
    for r in summary.itertuples(index=False):
        th = THESIS_SEASONALITY_MWH.get((r.approach, bool(r.oracle)))
        rows.append(
            {
                "approach": r.approach,
                "oracle": bool(r.oracle),
                "log months": int(r.count),
                "mean (MWh)": r.mean / 1000,
                "std (MWh)": r.std / 1000,
                "vs Default": percent(r.change_vs_default),
                "thesis mean (MWh)": th[0] if th else np.nan,
                "thesis std": th[1] if th and th[1] is not None else np.nan,
                "thesis vs Default": percent((th[0] - th_default) / th_default) if th else "",
            }
        )
    return pd.DataFrame(rows)


def seasonality_markdown(res, sb: SeasonalityBudget, table: pd.DataFrame) -> str:
    """Section 3 of THESIS_RESULTS.md."""
    return "\n".join(
        [
            "## 5. Seasonality: annual energy per approach (thesis Figure 5.6)",
            "",
            f"B_Denver, {res.n_policies} policies. Default-controller logs "
            f"{', '.join(f'{p[0]} + {p[1]} d' for p in sb.log_periods())}; energy summed over the "
            "evaluated periods "
            f"{', '.join(f'{p[0]} + {p[1]} d' for p in res.periods)}. Oracle: per zone the best of the "
            f"selection's top-{sb.top_k} by ground truth ({sb.gt_protocol}; the periods' sum for fixed "
            "assignments, the period's own for rotation). Deployable oracle replacements: top-k ensembles "
            f"(mean / median action), UCB1 over the top-k arms, switching every {sb.ucb_interval_steps} "
            "steps in the running building (its energy includes the exploration), and the guard (run over the "
            "logs' own period, judged by the `site` objective; the zones it keeps hold their policy all year).",
            "",
            "Reduced compared with the thesis:",
            "",
            *[f"- {x}" for x in sb.reductions()],
            "- DomainAdaptation (monthly retraining) is not run",
            "",
            _md_table(table),
            "",
            "![seasonality](results_seasonality.png)",
            "",
            "Per chain: `results_seasonality.csv`.",
        ]
    )


# ------------------------------------------------------------------------------------------------ part 6: cost


def cost_markdown(cost: pd.DataFrame, workers) -> str:
    """Section 6 of THESIS_RESULTS.md: the wall time and simulations of each part."""
    shown = cost.rename(
        columns={
            "part": "part",
            "wall_s": "wall time (s)",
            "simulated": "EnergyPlus runs made",
            "reused": "found in the store",
        }
    )
    return "\n".join(
        [
            "## 6. Cost of each part",
            "",
            f"Wall time of each part of this run on this machine ({os.cpu_count()} CPU(s), {workers} worker(s)), "
            "with the EnergyPlus simulations it made and those it found already in the results store (a part "
            "reuses what an earlier part or an earlier run simulated with the same weights). Retraining counts one "
            "simulation per training episode and one per evaluation; seasonality counts one per evaluated period "
            "of each chain it ran (and a stored chain as one found), its own ground-truth sweep not included.",
            "",
            _md_table(shown, floatfmt=".0f"),
        ]
    )


# ------------------------------------------------------------------------------------------------ the document


def header_markdown(
    budget: ThesisBudget, library, lib, *, out_dir, parts, workers, overrides, wall: Mapping[str, float], command
) -> str:
    """The head of THESIS_RESULTS.md: how it was generated, on what, and what is reduced compared with the thesis."""
    infos = [library.info] if isinstance(library.info, Mapping) else []
    infos = [s for i in infos for s in (i.get("sets") or {"": i}).values() if isinstance(s, Mapping)]
    runs = [r for i in infos for r in (i.get("runs") or {}).values()]
    train_cmds = sorted({str(r.get("command")) for r in runs if r.get("command")})
    what = f"set `{'`, `'.join(library.sets)}`" if library.sets else f"`{Path(library.directory).name}`"
    cmd = command or f"bsel experiments thesis --budget {budget.name} --out {out_dir}"
    version = code_version()
    header = [
        "# Results: how much bsel saves, and when its answers can be trusted",
        "",
        "*Generated by `bsel experiments thesis`; do not edit by hand: rerun the command.*",
        "",
        f"- generated: {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC by {version}"
        + (" (uncommitted changes in the code)" if version.endswith("-dirty") else " (clean checkout)"),
        f"- command: `{cmd}`",
        f"- Python: `from bsel.experiments.thesis import run_thesis_experiments; "
        f"run_thesis_experiments({str(out_dir)!r}, {budget.name!r}, workers={workers!r}"
        + (f", overrides={dict(overrides)!r}" if overrides else "")
        + ")`",
        f"- budget: `{budget.name}`; policy library {what} ({len(library.ids)} policies, "
        f"{len(lib.ids)} used); parts: {', '.join(parts)}",
        f"- machine: {platform.machine()}, {os.cpu_count()} CPU(s), {workers} worker(s); total wall time "
        f"{wall.get('total', 0.0):.0f} s (section 6)",
        f"- thesis numbers are quoted from {THESIS_SOURCE} (sections 4.3.3, 4.3.4, 5.2.4) and only where its text "
        "states them",
        *(["- library trained with: " + "; ".join(f"`{c}`" for c in train_cmds)] if train_cmds else []),
        "",
        "Reduced compared with the thesis:",
        "",
        *[f"- {x}" for x in budget.reductions()],
        "",
    ]
    return "\n".join(header)


def run_thesis_experiments(
    out_dir: str | os.PathLike[str] = "docs",
    budget: ThesisBudget | str = "small",
    *,
    library=None,
    library_dir: str | os.PathLike[str] | None = None,
    store=None,
    store_path: str | os.PathLike[str] | None = "results/bsel.duckdb",
    work_dir: str | os.PathLike[str] | None = None,
    workers: int | None = 2,
    ray_address: str | None = None,
    parts: Sequence[str] = PARTS,
    overrides: Mapping[str, Any] | None = None,
    progress: bool = True,
    command: str | None = None,
) -> dict[str, Any]:
    """Run the study under ``budget`` and write ``<out_dir>/THESIS_RESULTS.md`` with its figures and CSVs.

    Parameters
    ----------
    out_dir : where ``THESIS_RESULTS.md``, ``results_*.png`` and ``results_*.csv`` are written.
    budget : a preset name of :data:`BUDGETS` (``tiny``, ``small``, ``medium``, ``full``) or a
        :class:`ThesisBudget`; ``overrides`` replaces fields of it.
    library, library_dir : the policy library (default ``policy_library/``).
    store, store_path : the results store (simulations, ground truth and selections resume through it);
        ``store_path=None`` and no store: nothing is kept.
    work_dir : the retraining runs' folders (default: ``study-<budget>`` beside the store, or in ``out_dir``).
    workers, ray_address : Ray (``workers=0``: no Ray, everything in this process).
    parts : which of :data:`PARTS` to run.
    progress : tqdm bars.
    command : the command line to record (the CLI passes its own).

    Returns
    -------
    dict ``{"results": path, "figures": [paths], "tables": [paths], "wall_s": {part: seconds}, "cost": rows,
    "budget", "n_policies"}``.
    """
    from bsel.policies import DEFAULT_LIBRARY_DIR, PolicyLibrary
    from bsel.store import ResultsStore

    t_all = time.perf_counter()
    budget = resolve_budget(budget, overrides)
    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        raise ValueError(f"unknown parts {unknown}; expected some of {list(PARTS)}")
    parts = [p for p in PARTS if p in parts]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if library is None:
        library = PolicyLibrary.load(library_dir or DEFAULT_LIBRARY_DIR)
    if store is None and store_path is not None:
        store = ResultsStore(store_path)
    if work_dir is None:
        work_dir = (Path(store.path).parent if store is not None else out) / f"study-{budget.name}"
    lib = study_library(library, budget)
    options = {**dict(budget.selection), "seed": budget.seed}
    zones = list(budget.zones) if budget.zones else None
    wall: dict[str, float] = {}
    cost: list[dict[str, Any]] = []
    sections: list[str] = []
    figure_paths: list[str] = []
    tables: list[str] = []
    use_ray = not (workers == 0 and ray_address is None)

    def write(frame: pd.DataFrame, name: str, plot=None) -> None:
        frame.to_csv(out / f"results_{name}.csv", index=False)
        tables.append(str(out / f"results_{name}.csv"))
        if plot is not None:
            plot(frame, out / f"results_{name}.png")
            figure_paths.append(str(out / f"results_{name}.png"))

    with ray_session(workers, ray_address) if use_ray else contextlib.nullcontext():
        lib_ref = lib
        if use_ray:
            import ray

            lib_ref = ray.put(lib)
        ctx = StudyContext(budget, lib, lib_ref, {}, store, options, zones, workers, ray_address, progress)

        def timed(name: str, fn):
            t0, sim0, reused0, gt0 = time.perf_counter(), ctx.runs.simulated, ctx.runs.reused, ctx.gt_runs
            result = fn()
            wall[name] = time.perf_counter() - t0
            cost.append(
                {
                    "part": name,
                    "wall_s": wall[name],
                    "simulated": ctx.runs.simulated - sim0 + ctx.gt_runs - gt0 + extra.pop(name, 0),
                    "reused": ctx.runs.reused - reused0 + extra_reused.pop(name, 0),
                }
            )
            return result

        extra: dict[str, int] = {}  # simulations a part counts itself (retraining episodes, seasonality chains)
        extra_reused: dict[str, int] = {}
        if "headroom" in parts:
            rows = timed("headroom", lambda: headroom_part(ctx))
            write(rows, "headroom", figures.plot_headroom)
            sections.append(headroom_markdown(budget, rows))

        if "ranking" in parts:
            part = timed("ranking", lambda: exploration_part(ctx))
            write(part.metrics, "exploration", figures.plot_exploration)
            thesis_rows = thesis_ranking_table(part)
            sections.append(
                exploration_markdown(budget, part)
                + "\n\nIn the thesis's setting (B_Denver, the building's own logs, reward 3.1), next to the means "
                "its section 4.3.3 states:\n\n" + _md_table(thesis_rows) + "\n\n![exploration](results_exploration.png)"
            )

        if "transfer" in parts:
            transfer = timed("transfer", lambda: transfer_part(ctx))
            write(transfer, "transfer", figures.plot_transfer)
            sections.append(transfer_markdown(budget, transfer_table(transfer)))

        if "retraining" in parts:

            def retrain():
                part = retraining_part(ctx, Path(work_dir) / "retraining")
                extra["retraining"] = part.simulated
                return part

            part = timed("retraining", retrain)
            curves = pd.concat([c.assign(building=b) for b, c in part.curves.items()], ignore_index=True)
            flat = {b: (s.default, s.best_fixed) for b, s in part.summaries.items()}
            write(curves, "retraining", lambda f, p: figures.plot_retraining(f, p, flat))
            sections.append(retraining_markdown(budget, part))

        if "seasonality" in parts and budget.seasonality is not None:

            def seasons():
                res, sb = seasonality_part(ctx)
                stored = [c for c in res.chains if "from_store" in c.get("extra", {})]
                extra["seasonality"] = sum(len(c.get("period_kpis", [])) for c in res.chains if c not in stored)
                extra_reused["seasonality"] = len(stored)
                return res, sb

            res, sb = timed("seasonality", seasons)
            write(res.rows, "seasonality", figures.plot_seasonality)
            sections.append(seasonality_markdown(res, sb, seasonality_table(res.summary)))

    wall["total"] = time.perf_counter() - t_all
    cost.append(
        {"part": "total", "wall_s": wall["total"], **{k: sum(c[k] for c in cost) for k in ("simulated", "reused")}}
    )
    cost_frame = pd.DataFrame(cost)
    write(cost_frame, "cost")
    sections.append(cost_markdown(cost_frame, workers))
    header = header_markdown(
        budget, library, lib, out_dir=out_dir, parts=parts, workers=workers, overrides=overrides, wall=wall,
        command=command,
    )  # fmt: skip
    text = header + "\n" + "\n\n".join(sections) + "\n"
    results = out / "THESIS_RESULTS.md"
    tmp = results.with_suffix(".md.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(results)
    return {
        "results": str(results),
        "figures": figure_paths,
        "tables": tables,
        "wall_s": wall,
        "cost": cost,
        "budget": budget.name,
        "n_policies": len(lib.ids),
    }
