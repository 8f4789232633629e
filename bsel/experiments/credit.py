"""The zone-credit study (``docs/CREDIT.md``): which per-step zone reward ranks the library better under a
whole-building objective, the zone's energy *share* or the *building* credit (:mod:`bsel.ope.credit`).

The question each credit answers is the one-zone question: "zone z follows the policy, the others keep the
building's own controller; what is the whole building's objective over the period?". Its ground truth is the
one-zone protocol (:func:`bsel.experiments.ground_truth.ground_truth`, ``protocol="one-zone"``), scored by the
*building's* objective value of each run (:meth:`bsel.objective.Objective.value` of the run's KPIs), not by the
zone's own share.

Per building, exploration band (0: the building's own controller; ``b``: its minimum fraction plus seeded uniform
noise in ``[-b, b]``, independently per zone and step, :class:`bsel.logs.generate.ExplorationController`), credit
and OPE method, every sampled policy is scored on each zone's logs and the scores are compared with the ground
truth per zone (signed Spearman, normalised Regret@1 and @5, :mod:`bsel.ope.metrics`).

Credits compared (:data:`STUDY_CREDITS`):

- ``share``: today's zone reward, minus the zone's share of the building's HVAC energy and its discomfort.
- ``building``: the building's objective of the step, no control variate (``control_variate=False``).
- ``building_cv``: the same minus the leave-zone-out baseline of the context and the other zones' actions
  (:class:`bsel.ope.credit.BuildingCredit`; unbiased under independent exploration).
- ``building_cvo``: the baseline also regresses on the other zones' own reheat and discomfort of the step
  (``others="outcomes"``; unbiased only as far as a zone does not move the others' own reheat and comfort).

Ground-truth runs go to the results store (resumable: a rerun simulates only what is missing); logs are kept as
CSV files in ``log_dir`` when one is given (a rerun reads them back).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bsel.experiments.ground_truth import building_name, ground_truth, library_subset
from bsel.ope.methods import METHOD_LABELS, METHODS
from bsel.ope.metrics import ranking_metrics, spearman

__all__ = [
    "CREDIT_COLUMNS",
    "STUDY_CREDITS",
    "CreditStudy",
    "building_truth",
    "credit_markdown",
    "credit_study",
    "credit_summary",
    "period_agreement",
    "sample_across_clusters",
    "score_zone_credits",
]

#: The credits the study compares: ``(name, credit, keyword options of bsel.ope.credit.zone_credits)``.
STUDY_CREDITS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("share", "share", {}),
    ("building", "building", {"control_variate": False}),
    ("building_cv", "building", {"control_variate": True, "others": "actions"}),
    ("building_cvo", "building", {"control_variate": True, "others": "outcomes"}),
)
#: Columns of :attr:`CreditStudy.metrics` (the CSV).
CREDIT_COLUMNS = (
    "building",
    "band",
    "credit",
    "truth",
    "method",
    "zone",
    "spearman",
    "regret@1",
    "regret@5",
    "n_policies",
)


def sample_across_clusters(library, n: int, *, seed: int = 0, n_states: int = 10) -> np.ndarray:
    """``n`` library indices spread over the library's behaviour: K-Means with ``k = n`` on the policies'
    deterministic actions at ``n_states - 1`` pooled visited states (:mod:`bsel.selection.features`), and the
    member nearest each centroid. Sorted int ``[n]``."""
    from sklearn.cluster import KMeans
    from threadpoolctl import threadpool_limits

    from bsel.selection.clustering import nearest_to_own_centroid
    from bsel.selection.features import policy_features, pooled_feature_states

    p = len(library.ids)
    if not 1 <= n <= p:
        raise ValueError(f"n must be within 1..{p} (the library's policies), got {n}")
    x = policy_features(library.bank, pooled_feature_states(library, n_states, seed))
    with threadpool_limits(limits=1):
        km = KMeans(n_clusters=n, n_init=10, random_state=seed).fit(x)
    picks = nearest_to_own_centroid(x, km.labels_, km.cluster_centers_)
    return np.sort(picks[picks >= 0])


def building_truth(store, values: pd.DataFrame, objective: str = "site") -> pd.DataFrame:
    """The *building's* objective value of each one-zone run: ``policy_id, zone, value`` (higher is better).

    ``values`` are the stored one-zone ground truth rows (``policy_id, zone, run_id``, e.g.
    :attr:`~bsel.experiments.ground_truth.GroundTruthResult.values`); the value is
    :meth:`bsel.objective.Objective.value` of the run's KPIs (the whole building's weighted HVAC energy plus
    the comfort weight times the summed zone discomfort)."""
    from bsel.objective import get_objective

    obj = get_objective(objective)
    kpis = store.kpis(values["run_id"].tolist()).set_index("run_id")
    missing = sorted(set(values["run_id"]) - set(kpis.index))
    if missing:
        raise LookupError(f"the store has no KPIs for ground-truth run(s) {missing[:3]}")
    out = values[["policy_id", "zone", "run_id"]].copy()
    out["value"] = [obj.value(kpis.loc[r].to_dict()) for r in out["run_id"]]
    return out[["policy_id", "zone", "value"]].reset_index(drop=True)


def score_zone_credits(
    library,
    logs,
    objective: str = "site",
    methods: Sequence[str] | None = None,
    *,
    zones: Sequence[str] | None = None,
    credits: Sequence[tuple[str, str, dict[str, Any]]] = STUDY_CREDITS,
    seed: int = 0,
    options: dict[str, Any] | None = None,
) -> pd.DataFrame:
    """Scores of every policy of ``library`` by every method on each zone's logs, once per credit.

    ``credits`` are ``(name, credit, zone_credits options)`` (:data:`STUDY_CREDITS`); the estimators take the product's
    defaults (:class:`bsel.selection.SelectionConfig`: GK bandwidth 0.3, the air-loop-off steps left out) plus
    ``options``. Returns ``credit, zone, method, policy_id, score, ess`` (higher is better; the estimator's
    effective sample size); ``attrs["spread"]`` holds ``credit, zone, credit_std, rows, snipw_ess``: the standard
    deviation of each zone's per-row credit (kWh-eq per step), the rows scored and SNIPW's mean effective sample
    size over the policies."""
    from bsel.logs.loader import to_arrays
    from bsel.ope import compute_rewards, score_methods
    from bsel.ope.credit import zone_credits
    from bsel.selection import SelectionConfig

    config = SelectionConfig()
    methods = list(methods or METHODS)
    opts = {"bandwidth": float(config.bandwidth), **(options or {})}
    wanted = list(zones or logs.zones)
    bank = library.bank
    frames, spread = [], []
    for name, credit, credit_options in credits:
        per_zone = None
        if credit == "building":
            per_zone = zone_credits(logs, objective, zones=wanted, **credit_options)
        elif credit != "share":
            raise ValueError(f"unknown credit {credit!r} in credits")
        for zone in wanted:
            data = to_arrays(logs, zone, include_hvac_off=config.include_hvac_off)
            rewards = compute_rewards(data, objective, credit=None if per_zone is None else per_zone[zone])
            spread.append({"credit": name, "zone": zone, "credit_std": float(rewards.std()), "rows": len(rewards)})
            results = score_methods(
                methods,
                bank,
                data,
                reward=objective,
                random_state=seed,
                n_bootstrap=0,
                credit=None if per_zone is None else per_zone[zone],
                **opts,
            )
            for method, res in results.items():
                frames.append(
                    pd.DataFrame(
                        {
                            "credit": name,
                            "zone": zone,
                            "method": method,
                            "policy_id": bank.ids,
                            "score": res.scores,
                            "ess": res.diagnostics["ess"].to_numpy(),
                        }
                    )
                )
            spread[-1]["snipw_ess"] = (
                float(results["snipw"].diagnostics["ess"].mean()) if "snipw" in results else np.nan
            )
    out = pd.concat(frames, ignore_index=True)
    out.attrs["spread"] = pd.DataFrame(spread)
    return out


def _logs(spec, start: str, days: int, band: float, seed: int, log_dir: Path | None):
    """The logs of one band: read from ``log_dir`` when made before, else simulated (and written there)."""
    from bsel.experiments.study import log_task
    from bsel.logs import load_logs

    path = None
    if log_dir is not None:
        path = Path(log_dir) / f"{building_name(spec)}_{start}_{int(days)}d_band{band:g}_seed{seed}.csv"
        if path.exists():
            return load_logs(path, zones=spec.load().zone_names)
    table = log_task((spec, start, int(days), float(band), int(seed)))
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".csv.tmp")
        table.to_csv(tmp)
        tmp.replace(path)
    return table


@dataclass
class CreditStudy:
    """The credit study's results.

    Attributes
    ----------
    metrics : one row per (building, band, credit, truth, method, zone): :data:`CREDIT_COLUMNS`; ``truth`` is
        ``building`` (the study's question) or ``share`` (the zone's own share in the same one-zone runs: what the
        share credit estimates, a check that the estimators rank what their credit measures).
    table : per (building, band, credit, truth, method) the zones' means of ``spearman, regret@1, regret@5`` and
        ``zones``.
    truth : ``building, policy_id, zone, value``: the one-zone ground truth by the building's objective.
    setting : what ran (buildings, bands, periods, objective, policies, runs simulated).
    noise : per (building, band, credit), medians over zones of ``range_per_step`` (the gap between the best and
        the worst policy's true value, divided by the zone's logged steps: kWh-eq per step), ``credit_std`` (the
        standard deviation of the per-step credit), their ratio ``signal_to_noise`` and ``gap_in_se``, that gap in
        standard errors of a SNIPW estimate (``credit_std / sqrt(ESS)``, no value without exploration); and
        ``days_for_4_se``, the days of logs that would make the median gap 4 standard errors (an extrapolation:
        the ESS taken to grow in proportion to the days).
    agreement : ``building, zone, spearman``: how the one-zone runs rank the policies by the building's value and
        by the zone's own share (the value the share credit estimates).
    """

    metrics: pd.DataFrame
    table: pd.DataFrame
    truth: pd.DataFrame
    setting: dict[str, Any]
    noise: pd.DataFrame
    agreement: pd.DataFrame


def credit_study(
    buildings: Sequence[str] = ("B_SF", "B_Denver"),
    *,
    store,
    library=None,
    objective: str = "site",
    bands: Sequence[float] = (0.0, 0.1, 0.2),
    log_start: str = "01-01",
    log_days: int = 14,
    eval_start: str = "01-01",
    eval_days: int = 14,
    n_policies: int = 16,
    seed: int = 0,
    methods: Sequence[str] | None = None,
    zones: Sequence[str] | Mapping[str, Sequence[str]] | None = None,
    workers: int | None = 2,
    ray_address: str | None = None,
    log_dir: str | Path | None = None,
    progress: bool = True,
) -> CreditStudy:
    """Rank ``n_policies`` library policies (spread over its behaviour, :func:`sample_across_clusters`) per zone
    with every method and credit on logs of every band, against the one-zone ground truth by the building's
    objective (module docstring).

    Parameters
    ----------
    buildings : bundled building keys (:func:`bsel.buildings.get_building`).
    store : the :class:`~bsel.store.ResultsStore` of the ground-truth runs (resumable; required: the building's
        value is read from each run's KPIs).
    library : the :class:`~bsel.policies.PolicyLibrary` (default: the library set of ``objective``).
    objective : ``site`` or ``source`` (objectives whose ground truth the store keeps).
    bands : exploration half-widths of the logs (0: the building's own controller).
    log_start, log_days : the logs' period; eval_start, eval_days : the ground truth's.
    seed : the policies' sample, the logs' exploration and the estimators' seed.
    methods : OPE methods (default all of :data:`bsel.ope.METHODS`).
    zones : zones scored and simulated (default every VAV zone), or building -> its zones (a building not in the
        mapping: every zone).
    workers, ray_address, progress : the ground-truth sweep (:func:`~bsel.experiments.ground_truth.ground_truth`).
    log_dir : where logs are kept between runs (``None``: simulated each time).
    """
    from bsel.buildings import get_building
    from bsel.policies.sets import load_library_sets

    if store is None:
        raise ValueError("credit_study needs a results store: the building's value is read from the runs' KPIs")
    library = load_library_sets([objective]) if library is None else library
    idx = sample_across_clusters(library, min(int(n_policies), len(library.ids)), seed=seed)
    sub = library_subset(library, idx)
    frames, truths, spreads, agreement, runs = [], [], [], [], 0
    for building in buildings:
        spec = get_building(building)
        zb = zones.get(building) if isinstance(zones, Mapping) else zones
        res = ground_truth(
            spec, sub, eval_start, int(eval_days), "one-zone", objective, zones=zb, workers=workers, store=store,
            ray_address=ray_address, progress=progress,
        )  # fmt: skip
        runs += res.n_run
        truth = building_truth(store, res.values, objective)
        share_truth = res.values[["policy_id", "zone", "value"]]
        truths.append(truth.assign(building=building))
        joined = truth.merge(share_truth, on=["policy_id", "zone"], suffixes=("", "_share"))
        for zone, g in joined.groupby("zone", sort=True):
            agreement.append(
                {
                    "building": building,
                    "zone": zone,
                    "spearman": spearman(g["value"].to_numpy(), g["value_share"].to_numpy()),
                }
            )
        for band in bands:
            logs = _logs(spec, log_start, int(log_days), float(band), seed, None if log_dir is None else Path(log_dir))
            scores = score_zone_credits(sub, logs, objective, methods, zones=zb, seed=seed)
            rng = truth.groupby("zone")["value"].agg(lambda v: float(v.max() - v.min())).rename("true_range")
            spread = scores.attrs["spread"].merge(rng, left_on="zone", right_index=True)
            spreads.append(spread.assign(building=building, band=float(band)))
            for credit, g in scores.groupby("credit", sort=False):
                for truth_name, values in (("building", truth), ("share", share_truth)):
                    m = ranking_metrics(g[["policy_id", "zone", "method", "score"]], values, ks=(1, 5))
                    m.insert(0, "building", building)
                    m.insert(1, "band", float(band))
                    m.insert(2, "credit", credit)
                    m.insert(3, "truth", truth_name)
                    frames.append(m)
    metrics = pd.concat(frames, ignore_index=True)[list(CREDIT_COLUMNS)]
    keys = ["building", "band", "credit", "truth", "method"]
    table = (
        metrics.groupby(keys, sort=False)[["spearman", "regret@1", "regret@5"]]
        .mean()
        .join(metrics.groupby(keys, sort=False).size().rename("zones"))
        .reset_index()
    )
    setting = {
        "buildings": list(buildings),
        "objective": objective,
        "bands": [float(b) for b in bands],
        "logs": f"{log_start} + {int(log_days)} d",
        "ground_truth": f"{eval_start} + {int(eval_days)} d, one-zone",
        "policies": list(sub.ids),
        "zones": {b: sorted(set(t["zone"])) for b, t in zip(buildings, truths, strict=True)},
        "seed": int(seed),
        "runs_simulated": int(runs),
    }
    truth_all = pd.concat(truths, ignore_index=True)[["building", "policy_id", "zone", "value"]]
    s = pd.concat(spreads, ignore_index=True)
    # the best-worst gap of the true values per logged step, against the per-step credit's spread
    s["range_per_step"] = s["true_range"] / s["rows"]
    s["signal_to_noise"] = s["range_per_step"] / s["credit_std"]
    # the gap in standard errors of a SNIPW estimate (credit_std / sqrt(ESS)); none without exploration (band 0:
    # every policy gets the same weight there, whatever the ESS)
    s["gap_in_se"] = np.where(s["band"] > 0, s["signal_to_noise"] * np.sqrt(s["snipw_ess"]), np.nan)
    cols = ["range_per_step", "credit_std", "signal_to_noise", "gap_in_se"]
    noise = s.groupby(["building", "band", "credit"], sort=False)[cols].median().reset_index()
    # logs as long as this would make the median zone's gap 4 standard errors (the ESS grows with the days)
    noise["days_for_4_se"] = int(log_days) * (4.0 / noise["gap_in_se"]) ** 2
    return CreditStudy(metrics, table, truth_all, setting, noise, pd.DataFrame(agreement))


def _band_name(band: float) -> str:
    return "own controller" if band == 0 else f"+-{band:g}"


def credit_markdown(study: CreditStudy) -> str:
    """The study's tables as Markdown: per building, band, credit and method the zones' means against the building's
    value; per band and credit the means over buildings, methods and zones (against the building's value and
    against the zone's share); the signal and noise per step; how the two truths agree."""
    from bsel.markdown import markdown_table

    t = study.table[study.table["truth"] == "building"]
    shown = pd.DataFrame(
        {
            "building": t["building"],
            "logs": t["band"].map(_band_name),
            "credit": t["credit"],
            "method": t["method"].map(METHOD_LABELS),
            "Spearman": t["spearman"],
            "Regret@1": t["regret@1"],
            "Regret@5": t["regret@5"],
            "zones": t["zones"],
        }
    )
    noise = study.noise.assign(band=study.noise["band"].map(_band_name)).rename(columns={"band": "logs"})
    agree = study.agreement.groupby("building")["spearman"].agg(["mean", "min", "max", "size"]).reset_index()
    return "\n".join(
        [
            "Against the building's value (the one-zone question), means over zones:",
            "",
            markdown_table(shown, floatfmt=".3f"),
            "",
            "Per band and credit, means over buildings, methods and zones, against the building's value:",
            "",
            markdown_table(credit_summary(study, "building"), floatfmt=".3f"),
            "",
            "The same scores against the zone's own share in the same runs (what the share credit estimates):",
            "",
            markdown_table(credit_summary(study, "share"), floatfmt=".3f"),
            "",
            "Signal and noise per logged step (medians over zones; kWh-eq per step):",
            "",
            markdown_table(noise, floatfmt=".4f"),
            "",
            "Spearman between the building's value and the zone's share over the policies, per zone:",
            "",
            markdown_table(agree.rename(columns={"size": "zones"}), floatfmt=".3f"),
        ]
    )


def credit_summary(study: CreditStudy, truth: str = "building") -> pd.DataFrame:
    """Per (band, credit): the mean Spearman, Regret@1 and Regret@5 over buildings, methods and zones against
    ``truth`` (``building`` or ``share``), and the best method by mean Spearman (over buildings and zones) with it."""
    m = study.metrics[study.metrics["truth"] == truth]
    rows = []
    for (band, credit), g in m.groupby(["band", "credit"], sort=True):
        per_method = g.groupby("method")["spearman"].mean()
        best = per_method.idxmax() if per_method.notna().any() else None
        rows.append(
            {
                "logs": _band_name(float(band)),
                "credit": credit,
                "Spearman": g["spearman"].mean(),
                "Regret@1": g["regret@1"].mean(),
                "Regret@5": g["regret@5"].mean(),
                "best method": METHOD_LABELS.get(best, "-") if best else "-",
                "its Spearman": per_method.max() if best else np.nan,
            }
        )
    return pd.DataFrame(rows)


def period_agreement(
    building: str,
    *,
    store,
    library=None,
    objective: str = "site",
    start: str = "01-01",
    days: tuple[int, int] = (14, 31),
    n_policies: int = 16,
    seed: int = 0,
    zones: Sequence[str] | None = None,
    workers: int | None = 2,
    progress: bool = True,
) -> pd.DataFrame:
    """Whether a shorter ground-truth period ranks the policies as a longer one does: per zone, the Spearman
    correlation of the one-zone building values over ``start + days[0]`` and ``start + days[1]`` (the same policies
    as :func:`credit_study`; what is missing is simulated into ``store``). Columns ``zone, spearman, n_policies,
    same_best`` (whether both periods have the same best policy)."""
    from bsel.buildings import get_building
    from bsel.ope.metrics import spearman
    from bsel.policies.sets import load_library_sets

    library = load_library_sets([objective]) if library is None else library
    sub = library_subset(library, sample_across_clusters(library, min(int(n_policies), len(library.ids)), seed=seed))
    spec = get_building(building)
    values = []
    for d in days:
        res = ground_truth(spec, sub, start, int(d), "one-zone", objective, zones=zones, workers=workers, store=store,
                           progress=progress)  # fmt: skip
        values.append(building_truth(store, res.values, objective))
    joined = values[0].merge(values[1], on=["policy_id", "zone"], suffixes=("_a", "_b"))
    rows = []
    for zone, g in joined.groupby("zone", sort=True):
        rows.append(
            {
                "zone": zone,
                "spearman": spearman(g["value_a"].to_numpy(), g["value_b"].to_numpy()),
                "n_policies": len(g),
                "same_best": bool(
                    g.loc[g["value_a"].idxmax(), "policy_id"] == g.loc[g["value_b"].idxmax(), "policy_id"]
                ),
            }
        )
    return pd.DataFrame(rows, columns=["zone", "spearman", "n_policies", "same_best"])
