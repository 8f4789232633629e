"""Part 4 of the results document: retraining in the target building, the thesis's main evaluation.

Per retraining building, the GK -> SNIP* pick (objective ``site``, from the building's own January logs) is
fine-tuned there (``transfer``), next to the references with the same budget: per-zone PPO from scratch
(``marl``), one agent for all zones from scratch (``sarl``), and both warm-started by behaviour cloning on the
logs (``ws-ma``, ``ws-sa``); :mod:`bsel.policies.finetune`. Each method and seed is a run folder below the
study's folder (resumed when found), its deterministic evaluations are runs of kind ``finetune`` in the store, and
the curves are summarised against the building's own controller and the best fixed fraction over the same period
(:func:`bsel.policies.curves.summarise_curves`, as ``bsel finetune-report`` does).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from bsel.experiments.study import StudyContext
from bsel.policies.curves import RetrainingSummary, load_curves, summarise_curves
from bsel.selection import Assignment
from bsel.validation.baseline import DEFAULT_FRACTIONS, baseline_report

__all__ = ["RetrainingPart", "retraining_markdown", "retraining_part"]


@dataclass
class RetrainingPart:
    """Part 4's results: per building the curves (:func:`load_curves`'s frame), their summary and the folder;
    ``simulated`` the EnergyPlus runs made by this call (one per training episode and one per evaluation; a
    resumed run makes only its missing episodes)."""

    curves: dict[str, pd.DataFrame]
    summaries: dict[str, RetrainingSummary]
    folders: dict[str, Path]
    simulated: int = 0


def retraining_part(ctx: StudyContext, folder: str | Path) -> RetrainingPart:
    """Fine-tune and train the references in every retraining building (runs below ``folder/<building>``)."""
    from bsel.parallel import execute_in_order
    from bsel.policies.finetune import FinetuneConfig, finetune_task, store_evaluations
    from bsel.provenance import command_line

    budget = ctx.budget
    start, days = budget.retraining_start, budget.retraining_days
    log_key = lambda b: (b, budget.log_start, budget.log_days, 0.0)  # noqa: E731
    picks = ctx.selections([(log_key(b), "site", "gk", "snip") for b in budget.retraining_buildings])
    logs = ctx.logs([log_key(b) for b in budget.retraining_buildings])
    library_dir = getattr(ctx.lib, "directory", None)
    items, meta = [], []
    for b in budget.retraining_buildings:
        assignment = picks[(log_key(b), "site", "gk", "snip")].assignment()
        for method in budget.retraining_methods:
            for seed in range(budget.retraining_seeds):
                config = FinetuneConfig(
                    start=start, days=days, episodes=budget.retraining_episodes, objective="site", seed=seed,
                    method=method,
                )  # fmt: skip
                out = Path(folder) / b / f"{method}_s{seed}"
                lib_dir = library_dir if method == "transfer" else None
                items.append((ctx.spec(b), assignment, lib_dir, config, out, logs[log_key(b)], command_line()))
                meta.append((b, assignment))
    if any(method == "transfer" for method in budget.retraining_methods) and library_dir is None:
        raise ValueError("the transfer method needs a library saved in a folder")
    results = execute_in_order(
        finetune_task, items, workers=ctx.workers, ray_address=ctx.ray_address, progress=ctx.progress,
        desc="retraining runs",
    )  # fmt: skip
    simulated = 0
    for item, (b, assignment), (_rows, evaluations) in zip(items, meta, results, strict=True):
        simulated += sum(1 if ev["episode"] == 0 else 2 for ev in evaluations)
        if ctx.store is not None and evaluations:
            store_evaluations(ctx.store, ctx.spec(b).key, item[3], assignment, item[4].name, evaluations)
    curves, summaries, folders = {}, {}, {}
    for b in budget.retraining_buildings:
        spec = ctx.spec(b)
        candidates = {"Default": Assignment(), **{f"{f:.2f}": f for f in DEFAULT_FRACTIONS}}
        kpis = ctx.runs.kpis(spec, start, days, candidates)
        base = baseline_report(
            spec.key, start, days, "site", kpis["Default"], {f: kpis[f"{f:.2f}"] for f in DEFAULT_FRACTIONS}
        )
        folders[b] = Path(folder) / b
        curves[b] = load_curves(folders[b])
        summaries[b] = summarise_curves(curves[b], base)
    return RetrainingPart(curves, summaries, folders, simulated)


def retraining_markdown(budget, part: RetrainingPart) -> str:
    """Section 4 of THESIS_RESULTS.md."""
    blocks = []
    for b, summary in part.summaries.items():
        blocks += [f"### {b}", "", summary.to_markdown(), ""]
    return "\n".join(
        [
            "## 4. Retraining in the target building",
            "",
            f"Each method trains for {budget.retraining_episodes} episodes of {budget.retraining_days} days from "
            f"{budget.retraining_start} with {budget.retraining_seeds} seed(s), objective `site`; after every "
            "episode the policies run once without exploration, and that run is the curve's point (episode 0: "
            "before any update). `transfer` fine-tunes the GK -> SNIP* pick from the building's own logs; `marl` "
            "trains per-zone PPO from scratch, `sarl` one agent for all zones from scratch, `ws-ma` / `ws-sa` the "
            "same warm-started by behaviour cloning on the logs (docs/FINETUNE.md). Every method gets the same "
            "episodes, objective and PPO settings. The flat lines are the building's own controller and the best "
            "fixed fraction over the same period.",
            "",
            *blocks,
            "![retraining](results_retraining.png)",
            "",
            "Every episode of every run: `results_retraining.csv`.",
        ]
    )
