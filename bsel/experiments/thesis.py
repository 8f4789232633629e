"""The thesis experiments, regenerated under a compute budget: ``docs/RESULTS.md`` with PNG plots beside it.

:func:`run_thesis_experiments` runs, as far as the budget allows,

1. *Ranking* (thesis Figure 4.2): every OPE method (IPW, SNIPW, GK, GN*, SNIP*) ranks the library on each zone
   of B_Denver from default-controller January logs; Spearman and normalised Regret@5 per zone against the
   ground truth of January.
2. *Transfer* (Figures 4.3-4.5, episode 0): the two-step selections GK-SNIP*, GK-GK and SNIP*-SNIP* on B_Denver,
   B_SF and C, simulated next to the Default controller and the Best GT assignment.
3. *Seasonality* (Figure 5.6): :func:`bsel.experiments.seasonality.seasonality_study` on B_Denver, with the
   deployable replacements of the oracle.

and writes ``RESULTS.md`` (every number in it comes from this run or, marked as such, from the thesis text),
CSV tables and the plots. Nothing in the file is written by hand: rerun the command to refresh it. Each part is
computed by its ``*_part`` function (a :class:`RankingPart` or a DataFrame), tabulated by ``*_table`` and written
as Markdown by ``*_markdown``; the plots are ``_plot_*``.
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

from bsel.experiments.ground_truth import (
    best_assignment,
    building_name,
    ground_truth,
    library_subset,
    metrics_table,
    pick_policies,
    summarize_metrics,
)
from bsel.experiments.seasonality import SeasonalityBudget, seasonality_study
from bsel.ope.methods import METHOD_LABELS
from bsel.selection import Assignment, Selection
from bsel.validation import validate_many
from bsel.validation.rotation import records_to_logs
from bsel.validation.sweeps import SimTask, execute, ray_session, simulate_task

__all__ = [
    "BUDGETS",
    "METHOD_LABELS",
    "THESIS_RANKING",
    "THESIS_SEASONALITY_MWH",
    "THESIS_TRANSFER_MWH",
    "RankingPart",
    "ThesisBudget",
    "header_markdown",
    "ranking_markdown",
    "ranking_part",
    "run_thesis_experiments",
    "seasonality_markdown",
    "seasonality_part",
    "seasonality_table",
    "transfer_markdown",
    "transfer_part",
    "transfer_table",
]

PAIRS: tuple[tuple[str, str], ...] = (("gk", "snip"), ("gk", "gk"), ("snip", "snip"))

# --- numbers stated in the thesis text; nothing else ----------------------------------------------------
#: Section 4.3.3, Figure 4.2: mean Spearman per method and mean Regret@5 where the text gives it.
THESIS_RANKING = {
    "spearman": {"IPW": 0.71, "SNIPW": 0.12, "GK": 0.84, "GN*": 0.65, "SNIP*": 0.66},
    "regret@5": {"GK": 0.19, "SNIP*": 0.05},
}
#: Section 4.3.4, Figures 4.3-4.5: monthly (January) HVAC energy at episode 0 (before retraining), MWh.
THESIS_TRANSFER_MWH = {
    "B_Denver": {"Default": 6.98, "GK-SNIP*": 5.41, "Best GT": 3.99},
    "B_SF": {"Default": 3.96, "GK-SNIP*": 3.31, "Best GT": 2.01},
    "C": {"Default": 4.83, "GK-SNIP*": 4.71, "Best GT": 4.413},
}
#: Section 5.2.4, Figure 5.6: annual energy, mean and standard deviation over the log months, MWh.
THESIS_SEASONALITY_MWH = {
    ("Default", False): (113.21, None),
    ("SimplePolicyTransfer", False): (172.27, 72.64),
    ("PolicyRotation", False): (250.73, 37.24),
    ("NewReward", False): (133.67, 54.60),
    ("PolicyRotation+NewReward", False): (241.86, 53.53),
    ("SimplePolicyTransfer", True): (107.0, 17.63),
    ("PolicyRotation", True): (101.25, 7.55),
    ("NewReward", True): (98.39, 2.43),
    ("PolicyRotation+NewReward", True): (98.82, 9.03),
}
#: The publication the quoted numbers come from.
THESIS_SOURCE = "the thesis *Policy Selection for Transfer Learning in the Building Control Domain*"


@dataclass(frozen=True)
class ThesisBudget:
    """How much of the thesis's experiments to run.

    Attributes
    ----------
    name : the preset's name (recorded in RESULTS.md).
    n_policies : library policies used throughout (``None``: all); a seeded sample when ``sample_policies``.
    sample_policies : sample (else the first N).
    gt_protocol : ground-truth protocol (thesis: ``"one-zone"``).
    log_start, log_days : the default-controller logs the selections read (thesis: 15 days of January).
    ranking_building, ranking_methods : Figure 4.2's building and methods.
    eval_start, eval_days : the period of the ground truth and of the transfer runs (thesis: January).
    transfer_buildings : Figures 4.3-4.5's buildings.
    zones : restrict selection and ground truth to these zones (``None``: all).
    selection : keyword options of :class:`bsel.selection.SelectionConfig` for every selection.
    seasonality : the seasonality budget (``None``: skip Figure 5.6).
    seed : the one seed.
    """

    name: str = "small"
    n_policies: int | None = 32
    sample_policies: bool = True
    gt_protocol: str = "all-zones"
    log_start: str = "01-01"
    log_days: int = 15
    ranking_building: str = "B_Denver"
    ranking_methods: tuple[str, ...] = ("ipw", "snipw", "gk", "gn", "snip")
    eval_start: str = "01-01"
    eval_days: int = 31
    transfer_buildings: tuple[str, ...] = ("B_Denver", "B_SF", "C")
    zones: tuple[str, ...] | None = None
    selection: Mapping[str, Any] = field(default_factory=lambda: {"n_bootstrap": 0, "reward": "heating"})
    seasonality: SeasonalityBudget | None = None
    seed: int = 0

    def reductions(self) -> list[str]:
        out = []
        if self.n_policies is not None:
            how = "a seeded sample" if self.sample_policies else "the first"
            out.append(f"{how} of {self.n_policies} library policies everywhere (thesis: the whole library)")
        if self.gt_protocol != "one-zone":
            out.append(f"ground truth by the {self.gt_protocol} protocol (thesis: one-zone, policies x zones runs)")
        if (self.eval_start, self.eval_days) != ("01-01", 31):
            out.append(f"evaluation period {self.eval_start} + {self.eval_days} d (thesis: January)")
        if self.log_days != 15:
            out.append(f"{self.log_days} days of logs (thesis: 15)")
        if self.zones is not None:
            out.append(f"zones {list(self.zones)} only")
        out.append("episode 0 only: no retraining of the transferred policies (thesis: 500 episodes)")
        out.append("no MARL / SARL trained-from-scratch baselines, no warm-started (WS-SA/WS-MA) or DomainAdaptation")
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
            replacements=("Ensemble-mean",),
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


#: Budget presets: ``tiny`` (a smoke test, minutes), ``small`` (this project's figures on a 2-core machine),
#: ``medium`` and ``full`` (the thesis's scale: far beyond a laptop).
BUDGETS: dict[str, ThesisBudget] = {
    "tiny": ThesisBudget(
        name="tiny",
        n_policies=4,
        log_start="01-02",
        log_days=2,
        eval_start="01-03",
        eval_days=1,
        transfer_buildings=("B_Denver",),
        ranking_methods=("ipw", "gk", "snip"),
        selection={"n_bootstrap": 0, "k_clusters": 2, "reward": "heating"},
        seasonality=_seasonality("tiny"),
    ),
    "small": ThesisBudget(name="small", n_policies=24, seasonality=_seasonality("small")),
    "medium": ThesisBudget(name="medium", n_policies=120, seasonality=_seasonality("medium")),
    "full": ThesisBudget(name="full", n_policies=None, gt_protocol="one-zone", seasonality=_seasonality("full")),
}


def _budget(budget: ThesisBudget | str, overrides: Mapping[str, Any] | None) -> ThesisBudget:
    if isinstance(budget, str):
        if budget not in BUDGETS:
            raise ValueError(f"budget must be one of {sorted(BUDGETS)} or a ThesisBudget, got {budget!r}")
        budget = BUDGETS[budget]
    if overrides:
        budget = dataclasses.replace(budget, **dict(overrides))
    return budget


# ------------------------------------------------------------------------------------------------ tasks


def _rank_task(item: tuple) -> pd.DataFrame:
    import torch

    from bsel.experiments.seasonality import _resolve
    from bsel.selection import SelectionConfig, rank_all

    torch.set_num_threads(1)
    library, logs, method, options, zones = item
    return rank_all(_resolve(library), logs, method, SelectionConfig.from_dict(dict(options)), zones=zones)


def _select_task(item: tuple) -> Selection:
    """A Ray task: the selection of ``(library, logs, options, zones, building)``, without its in-memory parts."""
    import torch

    from bsel.experiments.seasonality import _resolve
    from bsel.selection import SelectionConfig, select

    torch.set_num_threads(1)
    library, logs, options, zones, building = item
    cfg = SelectionConfig.from_dict(dict(options))
    return Selection.from_dict(select(_resolve(library), logs, cfg, zones=zones, building=building).to_dict())


def _default_logs(specs, start, days, workers, ray_address, progress):
    tasks = [SimTask(key=s.key, spec=s, start=start, days=days, keep_records=True) for s in specs]
    out = {}
    for task, res in execute(
        simulate_task, tasks, workers=workers, ray_address=ray_address, progress=progress, desc="default logs"
    ):
        out[task.key] = records_to_logs(res.records, source=f"{task.key} default {start} +{days}d")
    return out


# ------------------------------------------------------------------------------------------------ plots


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plot_ranking(metrics: pd.DataFrame, path: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    methods = [m for m in METHOD_LABELS.values() if m in set(metrics["label"])]
    rng = np.random.default_rng(0)
    for ax, col, title in ((axes[0], "spearman", "Spearman rank correlation"), (axes[1], "regret@5", "Regret@5")):
        for i, m in enumerate(methods):
            vals = metrics.loc[metrics["label"] == m, col].dropna().to_numpy()
            ax.scatter(i + rng.uniform(-0.15, 0.15, len(vals)), vals, s=14, alpha=0.7, color="tab:blue")
            if len(vals):
                ax.hlines(vals.mean(), i - 0.3, i + 0.3, color="black", lw=2)
            thesis = THESIS_RANKING.get(col, {}).get(m)
            if thesis is not None:
                ax.scatter([i], [thesis], marker="x", s=60, color="tab:red", zorder=3)
        ax.set_xticks(range(len(methods)), methods)
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].scatter([], [], marker="x", color="tab:red", label="thesis mean")
    axes[0].hlines([], 0, 0, color="black", label="our mean")
    axes[0].legend(loc="lower left", fontsize=8)
    fig.suptitle("Ranking methods per zone (each dot one zone)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_transfer(transfer: pd.DataFrame, path: Path) -> None:
    plt = _plt()
    buildings = list(dict.fromkeys(transfer["building"]))
    fig, axes = plt.subplots(1, len(buildings), figsize=(4.2 * len(buildings), 4), squeeze=False)
    for ax, b in zip(axes[0], buildings, strict=True):
        t = transfer[transfer["building"] == b]
        labels = t["label"].tolist()
        x = np.arange(len(labels))
        ax.bar(x - 0.2, 100 * t["change_total_kwh"].fillna(0.0), 0.4, label="bsel (this run)", color="tab:blue")
        th = THESIS_TRANSFER_MWH.get(b, {})
        ref = th.get("Default")
        thesis_vals = [100 * (th[lbl] - ref) / ref if lbl in th and ref else np.nan for lbl in labels]
        ax.bar(x + 0.2, thesis_vals, 0.4, label="thesis (episode 0)", color="tab:red", alpha=0.7)
        ax.axhline(0, color="black", lw=0.8)
        ax.set_xticks(x, labels, rotation=30, ha="right")
        ax.set_ylabel("change of total HVAC energy vs Default (%)")
        ax.set_title(f"{b}: {t['period'].iloc[0]}")
        ax.grid(alpha=0.3, axis="y")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_seasonality(rows: pd.DataFrame, path: Path) -> None:
    plt = _plt()
    base = ["SimplePolicyTransfer", "PolicyRotation", "NewReward", "PolicyRotation+NewReward"]
    panels = [
        ("without oracle", [(a, False) for a in base]),
        ("with top-k oracle", [(a, True) for a in base]),
        (
            "oracle replacements (deployable)",
            [(a, False) for a in dict.fromkeys(rows["approach"]) if a.startswith(("Ensemble", "UCB"))],
        ),
    ]
    default = rows.loc[rows["approach"] == "Default", "total_kwh"]
    best = rows.loc[rows["approach"] == "Best GT", "total_kwh"]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5), sharey=True)
    for ax, (title, keys) in zip(axes, panels, strict=True):
        data, labels = [], []
        for a, o in keys:
            v = rows.loc[(rows["approach"] == a) & (rows["oracle"] == o), "total_kwh"].dropna().to_numpy() / 1000
            if len(v):
                data.append(v)
                labels.append(a.replace(" (", "\n("))
        if data:
            ax.boxplot(data)
            ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, ha="right", fontsize=8)
        if len(default):
            ax.axhline(default.mean() / 1000, color="tab:red", ls="--", label="Default")
        if len(best):
            ax.axhline(best.mean() / 1000, color="tab:green", ls=":", label="Best GT")
        ax.set_title(title)
        ax.grid(alpha=0.3, axis="y")
    axes[0].set_ylabel("energy over the evaluated periods (MWh)")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------------------------------------ report


def _md_table(frame: pd.DataFrame, floatfmt: str = ".3f") -> str:
    cols = list(frame.columns)
    lines = ["| " + " | ".join(str(c) for c in cols) + " |", "|" + "---|" * len(cols)]
    for row in frame.itertuples(index=False):
        cells = []
        for v in row:
            if isinstance(v, bool | np.bool_):
                cells.append("yes" if v else "no")
            elif isinstance(v, float | np.floating):
                cells.append("" if not np.isfinite(v) else format(float(v), floatfmt))
            elif v is None:
                cells.append("")
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _pct(x) -> str:
    return "" if x is None or not np.isfinite(x) else f"{100 * x:+.1f} %"


def _code_version() -> str:
    from bsel.provenance import code_version

    return code_version()


@dataclass
class _Context:
    """What every part of a run shares: the budget, the library (and its Ray reference), logs and ground truth."""

    budget: ThesisBudget
    lib: Any
    lib_ref: Any
    specs: dict[str, Any]
    logs: dict[str, Any]
    truths: dict[str, pd.DataFrame]
    store: Any
    options: dict[str, Any]
    zones: list[str] | None
    workers: int | None
    ray_address: str | None
    progress: bool


@dataclass
class RankingPart:
    """Figure 4.2: per-zone ranking metrics (``metrics``, one row per method and zone), the per-method summary
    ``table`` against the thesis's means, and the number of policies ranked."""

    metrics: pd.DataFrame
    table: pd.DataFrame
    n_policies: int


def ranking_part(ctx: _Context) -> RankingPart:
    """Rank the library with every method on the ranking building's zones; metrics against the ground truth."""
    budget = ctx.budget
    b = budget.ranking_building
    items = [(ctx.lib_ref, ctx.logs[b], m, ctx.options, ctx.zones) for m in budget.ranking_methods]
    frames = [
        df
        for _, df in execute(
            _rank_task, items, workers=ctx.workers, ray_address=ctx.ray_address, progress=ctx.progress,
            desc="ranking methods",
        )
    ]  # fmt: skip
    scores = pd.concat(frames, ignore_index=True)
    if ctx.store is not None:
        metrics = metrics_table(
            ctx.store,
            building_name(ctx.specs[b]),
            budget.eval_start,
            budget.eval_days,
            budget.gt_protocol,
            "heating",
            scores,
            ks=(1, 5),
            digests=ctx.lib,
        )
    else:
        from bsel.experiments.metrics import ranking_metrics

        metrics = ranking_metrics(scores[["policy_id", "zone", "method", "score"]], ctx.truths[b], ks=(1, 5))
    metrics["label"] = metrics["method"].map(METHOD_LABELS)
    summ = summarize_metrics(metrics)
    summ["label"] = summ["method"].map(METHOD_LABELS)
    table = pd.DataFrame(
        {
            "method": summ["label"],
            "Spearman mean": summ["spearman_mean"],
            "Spearman std": summ["spearman_std"],
            "thesis Spearman mean": [THESIS_RANKING["spearman"].get(m, np.nan) for m in summ["label"]],
            "Regret@1 mean": summ["regret@1_mean"],
            "Regret@5 mean": summ["regret@5_mean"],
            "thesis Regret@5 mean": [THESIS_RANKING["regret@5"].get(m, np.nan) for m in summ["label"]],
            "zones": summ["n_zones"],
        }
    )
    order = {v: i for i, v in enumerate(METHOD_LABELS.values())}
    table = table.sort_values("method", key=lambda s: s.map(order))
    n_pol = int(metrics["n_policies"].max()) if len(metrics) else 0
    return RankingPart(metrics=metrics, table=table, n_policies=n_pol)


def ranking_markdown(budget: ThesisBudget, part: RankingPart) -> str:
    """Section 1 of RESULTS.md."""
    return "\n".join(
        [
            "## 1. Ranking methods on B_Denver (thesis Figure 4.2)",
            "",
            f"Each method scores the {part.n_policies} policies on each zone's logs ({budget.log_days} day(s) "
            f"of the default controller from {budget.log_start}); the ground truth is the "
            f"{budget.gt_protocol} value over {budget.eval_start} + {budget.eval_days} d (minus the "
            "zone's reheat, reward 3.1). Spearman is signed; Regret@k is DOPE-normalised. Thesis values "
            "are the means its section 4.3.3 states (blank where it states none).",
            "",
            _md_table(part.table),
            "",
            "![ranking](results_ranking.png)",
            "",
            "Per-zone values: `results_ranking.csv`. A blank (NaN) Spearman means that in every zone "
            "all policies got the same score or the same true value.",
        ]
    )


def transfer_part(ctx: _Context) -> pd.DataFrame:
    """The two-step selections of :data:`PAIRS` per transfer building, validated next to Default and Best GT:
    one row per (building, controller), the columns of :func:`bsel.validation.validate_many` plus ``building``
    and ``period``."""
    budget = ctx.budget
    items = []
    for b in budget.transfer_buildings:
        for a, bb in PAIRS:
            opts = {**ctx.options, "step3_method": a, "step5_method": bb}
            items.append((ctx.lib_ref, ctx.logs[b], opts, ctx.zones, b))
    selections = {}
    for item, sel in execute(
        _select_task, items, workers=ctx.workers, ray_address=ctx.ray_address, progress=ctx.progress,
        desc="selections",
    ):  # fmt: skip
        o = item[2]
        selections[(item[4], f"{METHOD_LABELS[o['step3_method']]}-{METHOD_LABELS[o['step5_method']]}")] = sel
    frames = []
    for b in budget.transfer_buildings:
        labels = [f"{METHOD_LABELS[a]}-{METHOD_LABELS[bb]}" for a, bb in PAIRS]
        assignments = {lbl: selections[(b, lbl)] for lbl in labels}
        assignments["Best GT"] = Assignment(best_assignment(ctx.truths[b]))
        df = validate_many(
            ctx.specs[b],
            ctx.lib,
            assignments,
            budget.eval_start,
            budget.eval_days,
            ctx.store,
            workers=ctx.workers,
            ray_address=ctx.ray_address,
            progress=ctx.progress,
            label=f"thesis {budget.name}",
        )
        df.insert(0, "building", b)
        df.insert(1, "period", f"{budget.eval_start} + {budget.eval_days} d")
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


def transfer_table(transfer: pd.DataFrame) -> pd.DataFrame:
    """The transfer rows in MWh next to the thesis's episode-0 numbers (section 2's table)."""
    rows = []
    for r in transfer.itertuples(index=False):
        th = THESIS_TRANSFER_MWH.get(r.building, {})
        ref = th.get("Default")
        tv = th.get(r.label)
        rows.append(
            {
                "building": r.building,
                "controller": r.label,
                "HVAC electricity (MWh)": r.hvac_electricity_kwh / 1000,
                "gas (MWh)": r.gas_kwh / 1000,
                "total (MWh)": r.total_kwh / 1000,
                "vs Default": _pct(r.change_total_kwh),
                "discomfort (K*h)": r.discomfort_kh,
                "improvement": r.improvement if r.label != "Default" else None,
                "thesis (MWh)": tv if tv is not None else np.nan,
                "thesis vs Default": _pct((tv - ref) / ref) if tv is not None and ref else "",
            }
        )
    return pd.DataFrame(rows)


def transfer_markdown(budget: ThesisBudget, table: pd.DataFrame) -> str:
    """Section 2 of RESULTS.md."""
    return "\n".join(
        [
            "## 2. Transfer: GK-SNIP*, GK-GK and SNIP*-SNIP* against Default and Best GT (Figures 4.3-4.5)",
            "",
            "Two-step selections (method A for the clusters, method B within the top cluster) from "
            f"{budget.log_days} day(s) of default-controller logs from {budget.log_start}, simulated "
            f"over {budget.eval_start} + {budget.eval_days} d next to the building's own controller. "
            "The selections score the thesis reward 3.1 (the zone's reheat), as the thesis did. "
            f"Best GT: per zone the policy with the best {budget.gt_protocol} ground-truth value of the "
            "same period under that reward. Total = HVAC energy of every end use in every carrier, plant "
            "included (here electricity and natural gas; see docs/OBJECTIVE.md); *improvement* applies "
            "the METHOD.md 8 rule (site energy saved, discomfort within 5 %). The thesis's numbers are "
            "its episode-0 (before retraining) monthly HVAC energies; its models and energy accounting "
            "(reheat-centred) differ from ours, so compare the relative changes, not the MWh. A policy "
            "that is best for reheat can cost more at the meter: lower flows cut reheat and raise the "
            "air handler's gas heating.",
            "",
            _md_table(table),
            "",
            "![transfer](results_transfer.png)",
        ]
    )


def seasonality_part(ctx: _Context) -> tuple[Any, SeasonalityBudget]:
    """The seasonality study on B_Denver with the run's library subset; ``(SeasonalityResult, its budget)``."""
    from bsel.buildings import get_building

    budget = ctx.budget
    sb = dataclasses.replace(
        budget.seasonality,
        n_policies=None,  # the thesis subset is used as the library
        selection={**dict(budget.seasonality.selection), **dict(budget.selection)},
        seed=budget.seed,
    )
    res = seasonality_study(
        get_building("B_Denver"),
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
                "vs Default": _pct(r.change_vs_default),
                "thesis mean (MWh)": th[0] if th else np.nan,
                "thesis std": th[1] if th and th[1] is not None else np.nan,
                "thesis vs Default": _pct((th[0] - th_default) / th_default) if th else "",
            }
        )
    return pd.DataFrame(rows)


def seasonality_markdown(res, sb: SeasonalityBudget, table: pd.DataFrame) -> str:
    """Section 3 of RESULTS.md."""
    return "\n".join(
        [
            "## 3. Seasonality: annual energy per approach (Figure 5.6)",
            "",
            f"B_Denver, {res.n_policies} policies. Default-controller logs "
            f"{', '.join(f'{p[0]} + {p[1]} d' for p in sb.log_periods())}; energy summed over the "
            "evaluated periods "
            f"{', '.join(f'{p[0]} + {p[1]} d' for p in res.periods)}. Oracle: per zone the best of the "
            f"selection's top-{sb.top_k} by ground truth ({sb.gt_protocol}; the periods' sum for fixed "
            "assignments, the period's own for rotation). Deployable oracle replacements: top-k ensembles "
            f"(mean / median action) and UCB1 over the top-k arms, switching every {sb.ucb_interval_steps} "
            "steps in the running building (its energy includes the exploration).",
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


def header_markdown(
    budget: ThesisBudget, library, lib, *, out_dir, parts, workers, overrides, wall: Mapping[str, float], command
) -> str:
    """The head of RESULTS.md: how it was generated, on what, and what is reduced compared with the thesis."""
    runs = library.info.get("runs", {}) if isinstance(library.info, Mapping) else {}
    train_cmds = sorted({str(r.get("command")) for r in runs.values() if r.get("command")})
    cmd = command or f"bsel experiments thesis --budget {budget.name} --out {out_dir}"
    header = [
        "# Results: the thesis's experiments, rerun by bsel",
        "",
        "*Generated by `bsel.experiments.thesis.run_thesis_experiments`; do not edit by hand: rerun the command.*",
        "",
        f"- generated: {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC by {_code_version()}",
        f"- command: `{cmd}`",
        f"- Python: `from bsel.experiments.thesis import run_thesis_experiments; "
        f"run_thesis_experiments({str(out_dir)!r}, {budget.name!r}, workers={workers!r}"
        + (f", overrides={dict(overrides)!r}" if overrides else "")
        + ")`",
        f"- budget: `{budget.name}`; policy library `{Path(library.directory).name}` ({len(library.ids)} policies, "
        f"{len(lib.ids)} used); parts: {', '.join(parts)}",
        f"- machine: {platform.machine()}, {os.cpu_count()} CPU(s), {workers} Ray worker(s); wall time "
        + ", ".join(f"{k} {v:.0f} s" for k, v in wall.items()),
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


def _logs_and_truth(budget: ThesisBudget, specs, lib, store, zones, workers, ray_address, progress):
    """The default-controller logs and the ground truth of every building of the run."""
    logs = _default_logs(list(specs.values()), budget.log_start, budget.log_days, workers, ray_address, progress)
    truths: dict[str, pd.DataFrame] = {}
    for b, spec in specs.items():
        res = ground_truth(
            spec,
            lib,
            budget.eval_start,
            budget.eval_days,
            budget.gt_protocol,
            "heating",
            zones=zones,
            workers=workers,
            store=store,
            ray_address=ray_address,
            progress=progress,
        )
        truths[b] = res.values
    return logs, truths


def run_thesis_experiments(
    out_dir: str | os.PathLike[str] = "docs",
    budget: ThesisBudget | str = "small",
    *,
    library=None,
    library_dir: str | os.PathLike[str] | None = None,
    store=None,
    store_path: str | os.PathLike[str] | None = "results/bsel.duckdb",
    workers: int | None = 2,
    ray_address: str | None = None,
    parts: Sequence[str] = ("ranking", "transfer", "seasonality"),
    overrides: Mapping[str, Any] | None = None,
    progress: bool = True,
    command: str | None = None,
) -> dict[str, Any]:
    """Run the thesis experiments under ``budget`` and write ``<out_dir>/RESULTS.md`` with its plots and CSVs.

    Parameters
    ----------
    out_dir : where ``RESULTS.md``, ``results_*.png`` and ``results_*.csv`` are written.
    budget : a preset name of :data:`BUDGETS` (``tiny``, ``small``, ``medium``, ``full``) or a
        :class:`ThesisBudget`; ``overrides`` replaces fields of it.
    library, library_dir : the policy library (default ``policy_library/``).
    store, store_path : the results store (ground truth is resumable through it); ``store_path=None`` and no
        store: nothing is kept.
    workers, ray_address : Ray (``workers=0``: no Ray, everything in this process).
    parts : which of ``"ranking"``, ``"transfer"``, ``"seasonality"`` to run.
    progress : tqdm bars.
    command : the command line to record (the CLI passes its own).

    Returns
    -------
    dict ``{"results": path, "figures": [paths], "tables": [paths], "wall_s": {part: seconds}, ...}``.
    """
    from bsel.buildings import get_building
    from bsel.policies import DEFAULT_LIBRARY_DIR, PolicyLibrary
    from bsel.store import ResultsStore

    t_all = time.perf_counter()
    budget = _budget(budget, overrides)
    unknown = sorted(set(parts) - {"ranking", "transfer", "seasonality"})
    if unknown:
        raise ValueError(f"unknown parts {unknown}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if library is None:
        library = PolicyLibrary.load(library_dir or DEFAULT_LIBRARY_DIR)
    if store is None and store_path is not None:
        store = ResultsStore(store_path)
    idx = pick_policies(library, budget.n_policies, sample=budget.sample_policies, seed=budget.seed)
    lib = library_subset(library, idx) if len(idx) < len(library.ids) else library
    options = {**dict(budget.selection), "seed": budget.seed}
    zones = list(budget.zones) if budget.zones else None
    wall: dict[str, float] = {}
    sections: list[str] = []
    figures: list[str] = []
    tables: list[str] = []
    use_ray = not (workers == 0 and ray_address is None)

    buildings = []
    if "ranking" in parts:
        buildings.append(budget.ranking_building)
    if "transfer" in parts:
        buildings += [b for b in budget.transfer_buildings if b not in buildings]
    specs = {b: get_building(b) for b in buildings}

    def write(frame: pd.DataFrame, name: str, plot) -> None:
        frame.to_csv(out / f"results_{name}.csv", index=False)
        tables.append(str(out / f"results_{name}.csv"))
        plot(frame, out / f"results_{name}.png")
        figures.append(str(out / f"results_{name}.png"))

    with ray_session(workers, ray_address) if use_ray else contextlib.nullcontext():
        lib_ref = lib
        if use_ray and buildings:
            import ray

            lib_ref = ray.put(lib)
        t0 = time.perf_counter()
        logs, truths = _logs_and_truth(budget, specs, lib, store, zones, workers, ray_address, progress)
        wall["logs + ground truth"] = time.perf_counter() - t0
        ctx = _Context(budget, lib, lib_ref, specs, logs, truths, store, options, zones, workers, ray_address, progress)

        if "ranking" in parts:
            t0 = time.perf_counter()
            ranking = ranking_part(ctx)
            write(ranking.metrics, "ranking", _plot_ranking)
            wall["ranking"] = time.perf_counter() - t0
            sections.append(ranking_markdown(budget, ranking))

        if "transfer" in parts:
            t0 = time.perf_counter()
            transfer = transfer_part(ctx)
            write(transfer, "transfer", _plot_transfer)
            table = transfer_table(transfer)
            wall["transfer"] = time.perf_counter() - t0
            sections.append(transfer_markdown(budget, table))

        if "seasonality" in parts and budget.seasonality is not None:
            t0 = time.perf_counter()
            res, sb = seasonality_part(ctx)
            write(res.rows, "seasonality", _plot_seasonality)
            table = seasonality_table(res.summary)
            wall["seasonality"] = time.perf_counter() - t0
            sections.append(seasonality_markdown(res, sb, table))

    wall["total"] = time.perf_counter() - t_all
    header = header_markdown(
        budget, library, lib, out_dir=out_dir, parts=parts, workers=workers, overrides=overrides, wall=wall,
        command=command,
    )  # fmt: skip
    text = header + "\n" + "\n\n".join(sections) + "\n"
    results = out / "RESULTS.md"
    tmp = results.with_suffix(".md.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(results)
    summary = {
        "results": str(results),
        "figures": figures,
        "tables": tables,
        "wall_s": wall,
        "budget": budget.name,
        "n_policies": len(lib.ids),
    }
    return summary
