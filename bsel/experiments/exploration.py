"""Part 2 of the results document: how well each OPE method ranks the library, and how much exploration the logs
need for a ranking to be trusted.

Per ranking building, exploration band (0: the building's own controller as a BMS logs it; ``b``: its minimum
fraction plus seeded uniform noise in ``[-b, b]`` at every step) and objective, every method scores every policy of
the run on each zone's logs; the scores are compared per zone with the ground truth (signed Spearman, normalised
Regret@1 and @5, :mod:`bsel.ope.metrics`). The table also carries the methods' mean effective sample size
and coverage, the evidence the app shows per zone. The recommendation is read from the table: per band, the method
with the highest mean Spearman over the buildings and objectives.

Ground truth is by the run's protocol (all zones under the same policy); on the first ranking building a subset is
also measured by the thesis's one-zone protocol (one zone under the policy, the others under the building's
controller), and the two protocols' rankings are compared per zone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from bsel.experiments.ground_truth import building_name, compare_protocols, library_subset, pick_policies
from bsel.experiments.study import StudyContext
from bsel.markdown import markdown_table
from bsel.ope.methods import METHOD_LABELS
from bsel.ope.metrics import ranking_metrics

__all__ = ["ExplorationPart", "exploration_markdown", "exploration_part", "rank_task"]


def rank_task(item: tuple) -> pd.DataFrame:
    """A Ray task: :func:`bsel.selection.rank_all` of ``(library, logs, methods, options, zones)``."""
    import torch

    from bsel.experiments.seasonality import _resolve
    from bsel.selection import SelectionConfig, rank_all

    torch.set_num_threads(1)
    library, logs, methods, options, zones = item
    return rank_all(_resolve(library), logs, list(methods), SelectionConfig.from_dict(dict(options)), zones=zones)


@dataclass
class ExplorationPart:
    """Part 2's results.

    Attributes
    ----------
    metrics : one row per (building, band, objective, method, zone): ``spearman, regret@1, regret@5,
        n_policies`` and the zone's mean ``ess`` and ``coverage`` over the policies.
    table : per (building, band, objective, method) the zones' means.
    best : per band, the method with the highest mean Spearman over buildings and objectives, and that mean.
    protocols : per zone the Spearman correlation of the one-zone and all-zones values (``None`` when not run).
    protocol_setting : what the protocol comparison ran (building, policies, zones).
    """

    metrics: pd.DataFrame
    table: pd.DataFrame
    best: pd.DataFrame
    protocols: pd.DataFrame | None
    protocol_setting: dict


def exploration_part(ctx: StudyContext) -> ExplorationPart:
    """Rank with every method on logs of every band, against the ground truth (see the module docstring)."""
    from bsel.parallel import execute_in_order

    budget = ctx.budget
    start, days = budget.eval_start, budget.eval_days
    keys = [
        (b, budget.log_start, budget.log_days, float(band))
        for b in budget.ranking_buildings
        for band in budget.explore_bands
    ]
    logs = ctx.logs(keys)
    requests, items = [], []
    for key in keys:
        for objective in budget.ranking_objectives:
            requests.append((key, objective))
            items.append(
                (ctx.lib_ref, logs[key], budget.ranking_methods, {**ctx.options, "reward": objective}, ctx.zones)
            )
    ranked = execute_in_order(
        rank_task, items, workers=ctx.workers, ray_address=ctx.ray_address, progress=ctx.progress, desc="rankings"
    )
    frames = []
    for (key, objective), scores in zip(requests, ranked, strict=True):
        truth = ctx.truth(key[0], start, days, objective)
        m = ranking_metrics(scores[["policy_id", "zone", "method", "score"]], truth, ks=(1, 5))
        evidence = scores.groupby(["zone", "method"])[["ess", "coverage"]].mean().reset_index()
        m = m.merge(evidence, on=["zone", "method"], how="left")
        m.insert(0, "building", key[0])
        m.insert(1, "band", key[3])
        m.insert(2, "objective", objective)
        frames.append(m)
    metrics = pd.concat(frames, ignore_index=True)
    metrics["label"] = metrics["method"].map(METHOD_LABELS)
    cols = ["spearman", "regret@1", "regret@5", "ess", "coverage"]
    table = (
        metrics.groupby(["building", "band", "objective", "label"], sort=False)[cols]
        .mean()
        .join(metrics.groupby(["building", "band", "objective", "label"], sort=False).size().rename("zones"))
        .reset_index()
    )
    best_rows = []
    for band, g in table.groupby("band", sort=True):
        mean = g.groupby("label", sort=False)["spearman"].mean()
        if mean.notna().any():
            best_rows.append({"band": band, "method": mean.idxmax(), "spearman": float(mean.max())})
        else:
            best_rows.append({"band": band, "method": None, "spearman": np.nan})
    protocols, setting = _protocols(ctx)
    return ExplorationPart(metrics, table, pd.DataFrame(best_rows), protocols, setting)


def _protocols(ctx: StudyContext) -> tuple[pd.DataFrame | None, dict]:
    """The one-zone protocol on a subset of the first ranking building, compared with the all-zones values."""
    from bsel.experiments.ground_truth import ground_truth

    budget = ctx.budget
    if not budget.one_zone_policies or ctx.store is None:
        return None, {}
    building = budget.ranking_buildings[0]
    spec = ctx.spec(building)
    idx = pick_policies(ctx.lib, min(budget.one_zone_policies, len(ctx.lib.ids)), sample=True, seed=budget.seed)
    sub = library_subset(ctx.lib, idx)
    zones = list(ctx.zones or spec.load().zone_names)[: budget.one_zone_zones]
    res = ground_truth(
        spec,
        sub,
        budget.eval_start,
        budget.eval_days,
        "one-zone",
        "heating",
        zones=zones,
        workers=ctx.workers,
        store=ctx.store,
        ray_address=ctx.ray_address,
        progress=ctx.progress,
    )
    ctx.gt_runs += res.n_run
    ctx.truth(building, budget.eval_start, budget.eval_days, "heating")  # the all-zones values exist
    frames = []
    for reward in ("heating", "site"):
        c = compare_protocols(ctx.store, building_name(spec), budget.eval_start, budget.eval_days, reward, digests=sub)
        c.insert(0, "objective", reward)
        frames.append(c)
    setting = {"building": building, "policies": len(sub.ids), "zones": zones}
    return pd.concat(frames, ignore_index=True), setting


def _band_name(band: float) -> str:
    return "own controller" if band == 0 else f"+-{band:g}"


#: Regret@1 this close to the best method's counts as "about as good" in :func:`_product_default`.
NEAR_REGRET = 0.02


def _product_default(table: pd.DataFrame) -> list[str]:
    """Sentences that hold the product's default pair (:class:`~bsel.selection.SelectionConfig`) against the table,
    by each method's role: the step-3 method ranks the clusters (judged by Spearman), the step-5 method picks
    within the top cluster (judged by Regret@1, the pick's shortfall). Per band, over buildings and objectives and
    for `site` alone: the best method for each role and the one the product uses (step-5 method ``"auto"``: the
    rule of
    :func:`bsel.selection.config.auto_step5_method` for logs of that band)."""
    from bsel.selection import SelectionConfig
    from bsel.selection.config import EXPLORING_DISTINCT

    config = SelectionConfig()
    a = METHOD_LABELS[config.step3_method]

    def step5_method(band: float) -> str:
        """The product's step-5 method on logs of ``band``: uniform noise of half-width ``band`` has standard
        deviation ``band / sqrt(3)`` and many distinct values; the controller's own logs have one."""
        distinct = EXPLORING_DISTINCT if band > 0 else 1
        return METHOD_LABELS[config.step5_for(band / 3**0.5, distinct)]

    out = [
        f"- the product's default: {a} ranks the clusters; the step-5 method is {METHOD_LABELS[config.step5_method]} "
        "(per zone from its logs). Per band, the best method for each role (mean over the settings):"
    ]
    agree = {"all": [0, 0, 0], "site": [0, 0, 0]}
    for scope, rows in (("all", table), ("site", table[table["objective"] == "site"])):
        for band, g in rows.groupby("band", sort=True):
            spearman = g.groupby("label", sort=False)["spearman"].mean().dropna()
            regret = g.groupby("label", sort=False)["regret@1"].mean().dropna()
            if regret.empty:
                continue
            used = step5_method(float(band))
            agree[scope][1] += 1
            agree[scope][0] += int(regret.idxmin() == used)
            agree[scope][2] += int(regret.get(used, np.inf) <= regret.min() + NEAR_REGRET)
            ranks = (
                f"clusters: {spearman.idxmax()} (Spearman {spearman.max():.2f}; {a} {spearman.get(a, np.nan):.2f})"
                if not spearman.empty
                else "clusters: no method ranks"
            )
            out.append(
                f"  - {'every objective' if scope == 'all' else 'site only'}, logs {_band_name(float(band))}: "
                f"{ranks}; the pick: {regret.idxmin()} (Regret@1 {regret.min():.3f}); the product's step-5 method "
                f"{used}: " + (f"{regret[used]:.3f}" if used in regret else "not run at this budget")
            )
    for scope, (hit, n, near) in agree.items():
        what = "over every objective" if scope == "all" else "for site alone"
        out.append(
            f"- the product's step-5 method is the best pick {what} in {hit} of {n} bands, and within {NEAR_REGRET:g} "
            f"of the best's Regret@1 in {near} of {n}"
        )
    return out


def exploration_markdown(budget, part: ExplorationPart) -> str:
    """Section 2 of THESIS_RESULTS.md."""
    t = part.table
    shown = pd.DataFrame(
        {
            "building": t["building"],
            "logs": t["band"].map(_band_name),
            "objective": t["objective"],
            "method": t["label"],
            "Spearman": t["spearman"],
            "Regret@1": t["regret@1"],
            "Regret@5": t["regret@5"],
            "ESS": t["ess"],
            "coverage": t["coverage"],
            "zones": t["zones"],
        }
    )
    best = [
        f"- logs {_band_name(r.band)}: "
        + (
            f"{r.method} ranks best (mean Spearman {r.spearman:.2f} over buildings and objectives)"
            if r.method is not None
            else "no method ranks at all (every score or every true value equal)"
        )
        for r in part.best.itertuples(index=False)
    ]
    best += _product_default(t)
    proto = []
    if part.protocols is not None:
        for objective, g in part.protocols.groupby("objective", sort=False):
            mean = g["spearman"].mean()
            agreement = f"{mean:.2f}" if mean == mean else "undefined (every policy had the same value)"
            proto.append(
                f"- {objective}: mean Spearman between the protocols' rankings {agreement} over {len(g)} zones"
            )
        s = part.protocol_setting
        proto.insert(
            0,
            f"The one-zone protocol on {s['building']}, {s['policies']} policies x zones {', '.join(s['zones'])}, "
            "against the all-zones values of the same policies:",
        )
    return "\n".join(
        [
            "## 2. Ranking quality against exploration in the logs",
            "",
            f"Each method scores the run's policies on {budget.log_days} days of logs from {budget.log_start}: "
            "the building's own controller (as a BMS logs it), or that controller with its minimum fraction varied "
            "at random, uniformly within the band, at every step (`bsel logs generate --explore`). The ground truth "
            f"is the {budget.gt_protocol} value over {budget.eval_start} + {budget.eval_days} d under the same "
            "objective: `heating` (the thesis's reward, the zone's reheat) or `site`. Spearman is signed; "
            "Regret@k is normalised (0: the best policy is among the k best-scored). ESS: the estimator's effective "
            "sample size; coverage: the share of logged actions within the policy's reach. Means over zones; a blank "
            "Spearman means every policy got the same score in every zone.",
            "",
            markdown_table(shown, floatfmt=".3f"),
            "",
            "Which method the evidence supports, per exploration band:",
            "",
            *best,
            "",
            *proto,
            *([""] if proto else []),
            "Per zone: `results_exploration.csv`.",
        ]
    )
