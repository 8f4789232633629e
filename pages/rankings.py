"""Rankings: every OPE method's ranking of the library per zone, how far the methods agree, the estimators'
diagnostics, and Spearman / Regret@k against the ground truth when the store has it."""

from __future__ import annotations

import numpy as np
import pandas as pd
import streamlit as st

from bsel.app.charts import agreement_heatmap, score_strip
from bsel.app.context import load_inputs
from bsel.app.engine import method_agreement
from bsel.app.frame import page_guard
from bsel.app.labels import METHOD_GLOSSARY, policy_labels
from bsel.app.loaders import library_digests, store_ground_truth, store_ground_truth_settings
from bsel.app.state import REWARD_LABELS, get_options, get_settings
from bsel.app.ui import show_error
from bsel.app.views import current_rankings, current_selection, policy_metadata, zone_logged_value
from bsel.ope import METHOD_LABELS, method_label

#: What a rank column says for a method that gives every policy of the zone the same score.
CANNOT_RANK = "cannot rank (all scores equal)"


def _side_by_side(zone_rank: pd.DataFrame, meta: pd.DataFrame, methods: list[str], names: dict) -> pd.DataFrame:
    """One row per policy: its plain label and id, rank and score of each method ("cannot rank" for a method that
    gives every policy the same score), best (by the first method that ranks) first."""
    wide_rank = zone_rank.pivot_table(index="policy_id", columns="method", values="rank", aggfunc="first")
    wide_score = zone_rank.pivot_table(index="policy_id", columns="method", values="score", aggfunc="first")
    out = pd.DataFrame(index=wide_rank.index)
    ranking = [m for m in methods if m in wide_score and wide_score[m].nunique() > 1]
    for m in methods:
        if m in wide_rank:
            label = method_label(m)
            out[f"{label} rank"] = wide_rank[m].astype("Int64") if m in ranking else CANNOT_RANK
            out[f"{label} score"] = wide_score[m]
    out = out.reset_index()
    out.insert(0, "policy", out["policy_id"].map(lambda p: names.get(p, p)))
    out = out.merge(meta, on="policy_id", how="left")
    first = f"{method_label((ranking or methods)[0])} rank"
    return out.sort_values(first, kind="stable") if first in out and ranking else out


def _diagnostics(rankings: pd.DataFrame) -> pd.DataFrame:
    """Per zone and method: rows used, median effective sample size (and share of rows), median coverage, as
    text ("not computed" where a method has no such diagnostic)."""
    frame = rankings.assign(ess_fraction=rankings["ess"] / rankings["rows_used"])
    g = frame.groupby(["zone", "method"], sort=True)
    out = g.agg(
        rows_used=("rows_used", "max"),
        median_ess=("ess", "median"),
        median_ess_fraction=("ess_fraction", "median"),
        median_coverage=("coverage", "median"),
        distinct_scores=("score", "nunique"),
    ).reset_index()
    out["method"] = out["method"].map(method_label)

    def text(values: pd.Series, fmt: str, unit: str = "") -> pd.Series:
        return values.map(lambda v: format(v, fmt) + unit if pd.notna(v) and np.isfinite(v) else "not computed")

    return pd.DataFrame(
        {
            "zone": out["zone"],
            "method": out["method"],
            "rows used": out["rows_used"].astype("Int64"),
            "median effective sample size": text(out["median_ess"], ",.1f"),
            "median share of the rows": text(100 * out["median_ess_fraction"], ".1f", " %"),
            "median coverage": text(100 * out["median_coverage"], ".0f", " %"),
            "distinct scores": out["distinct_scores"],
        }
    )


def _num(v: float, fmt: str) -> str | None:
    return format(float(v), fmt) if v is not None and np.isfinite(float(v)) else None


def _evidence(zone_rank: pd.DataFrame, methods: list[str], logged: float, names: dict[str, str]) -> pd.DataFrame:
    """Per method, the evidence for its best policy in one zone among all the library's policies: effective sample
    size (and its share of the rows), coverage of the logged actions, the estimator's interval, and "supported" or
    "weak" with the reasons, by the rule the selection's pick is judged by
    (:func:`bsel.selection.evidence.score_evidence`; ``logged``: the logged behaviour's own value; ``names``:
    policy id -> its plain label)."""
    from bsel.selection.evidence import score_evidence

    rows = []
    for m in methods:
        part = zone_rank[zone_rank["method"] == m]
        if part.empty:
            continue
        best = part.sort_values("rank", kind="stable").iloc[0]
        tied = part["score"].nunique() <= 1
        n = int(best.get("rows_used") or 0)
        ess, cov = float(best.get("ess", np.nan)), float(best.get("coverage", np.nan))
        lo_v, hi_v = float(best.get("ci_low", np.nan)), float(best.get("ci_high", np.nan))
        evidence, reasons = score_evidence(m, part["score"].to_numpy(), ess, n, cov, lo_v, hi_v, logged)
        lo, hi = _num(lo_v, ".4g"), _num(hi_v, ".4g")
        rows.append(
            {
                "method": method_label(m),
                "best policy": CANNOT_RANK if tied else names.get(best["policy_id"], best["policy_id"]),
                "policy id": "" if tied else best["policy_id"],
                "rows used": n,
                "effective sample size": (
                    f"{ess:,.1f} ({100 * ess / n:.1f} % of the rows)" if np.isfinite(ess) and n > 0 else "not computed"
                ),
                "coverage": f"{100 * cov:.0f} %" if np.isfinite(cov) else "not computed",
                "interval of the score": f"{lo} .. {hi}" if lo and hi else "none (this method gives no interval)",
                "evidence": evidence,
                "why weak": "; ".join(reasons),
            }
        )
    return pd.DataFrame(rows)


def _ground_truth_how(building: str, reward: str) -> str:
    """Which command simulates the ground truth (the app does not: one EnergyPlus run per policy)."""
    return (
        "The app does not simulate it: a ground truth needs one EnergyPlus run per policy of the library for "
        f"{building} under the {reward} objective, which is a job for the command line, not for this page."
    )


def _glossary() -> None:
    with st.expander("What the method names mean"):
        st.markdown("\n".join(f"- **{name}**: {text}" for name, text in METHOD_GLOSSARY.items()))


def _ground_truth(rankings: pd.DataFrame, library, building: str, reward: str, top_k: int) -> None:
    settings = get_settings()
    st.subheader("Against the ground truth")
    digests = library_digests(library)  # only values simulated with exactly these weights are used
    try:
        gts = store_ground_truth_settings(str(settings.store_path), building, digests)
        if gts.empty or not (gts["reward"] == reward).any():
            stored = store_ground_truth_settings(str(settings.store_path), building)
        else:
            stored = gts
    except Exception as exc:  # noqa: BLE001
        show_error(exc, "The results store could not be read")
        return
    gts = gts[gts["reward"] == reward] if len(gts) else gts
    if gts.empty:
        if len(stored) and (stored["reward"] == reward).any():
            st.info(
                f"The ground truth stored for {building} with reward {REWARD_LABELS.get(reward, reward)} was "
                "simulated with other weights than this library's (the library was retrained, or is another one "
                "with the same policy ids), so it is not used. " + _ground_truth_how(building, reward)
            )
        else:
            st.info(
                f"No ground truth for {building} with reward {REWARD_LABELS.get(reward, reward)} in the results store "
                "yet. " + _ground_truth_how(building, reward)
            )
        return
    labels = [
        f"{r.period_start}, {r.days} days, {r.protocol} ({r.n_policies} policies, {r.n_zones} zones)"
        for r in gts.itertuples()
    ]
    i = st.selectbox("Ground-truth setting", range(len(labels)), format_func=lambda j: labels[j])
    row = gts.iloc[int(i)]
    truth = store_ground_truth(
        str(settings.store_path), building, row["period_start"], int(row["days"]), row["protocol"], reward, digests
    )
    from bsel.ope.metrics import ranking_metrics

    ks = sorted({1, int(top_k)})
    metrics = ranking_metrics(rankings[["policy_id", "zone", "method", "score"]], truth, ks=ks)
    if metrics.empty:
        st.info("The ground truth shares no (policy, zone) with these rankings (another library?).")
        return
    metrics["method"] = metrics["method"].map(method_label)
    mean = metrics.groupby("method")[["spearman", *(f"regret@{k}" for k in ks)]].mean().reset_index()
    c1, c2 = st.columns(2)
    c1.markdown("**Mean over zones**")
    c1.dataframe(mean, hide_index=True, width="stretch")
    import plotly.express as px

    fig = px.box(
        metrics,
        x="method",
        y="spearman",
        points="all",
        hover_data=["zone"],
        title="Spearman correlation with the true values, per zone",
    )
    c2.plotly_chart(fig, width="stretch")
    with st.expander("Per zone"):
        st.dataframe(metrics, hide_index=True, width="stretch")


def _render() -> None:
    st.title("Rankings")
    options = get_options()
    inputs = load_inputs()
    rankings = current_rankings(inputs, options)
    if rankings is None:
        return
    selection = current_selection(inputs, options)
    methods = [m for m in dict.fromkeys(rankings["method"])]
    order = [options.step3_method, options.step5_method] + [
        m for m in methods if m not in (options.step3_method, options.step5_method)
    ]
    methods = [m for m in dict.fromkeys(order) if m in methods]
    st.caption(
        f"{len(inputs.library)} policies scored by {', '.join(method_label(m) for m in methods)} in "
        f"{rankings['zone'].nunique()} zones; reward {REWARD_LABELS[options.reward]}; higher score = better."
    )
    _glossary()
    zones = sorted(rankings["zone"].unique())
    zone = st.selectbox("Zone", zones, key="rankings_zone")
    zone_rank = rankings[rankings["zone"] == zone]
    meta = policy_metadata(inputs)
    names = policy_labels(inputs.library.manifest)
    st.subheader(f"{zone}: rankings side by side")
    st.dataframe(
        _side_by_side(zone_rank, meta, methods, names),
        hide_index=True,
        width="stretch",
        height=360,
        key="rankings_side_by_side",
    )
    tied = [method_label(m) for m in methods if zone_rank.loc[zone_rank["method"] == m, "score"].nunique() <= 1]
    if tied:
        st.caption(
            f"{', '.join(tied)} cannot rank in {zone}: every policy gets the same score (the logs never explore, so "
            "the weights are the same for every policy). They are left out of the chart below."
        )

    picked = [selection.zones[zone].policy_id] if selection is not None and zone in selection.zones else []
    c1, c2 = st.columns(2)
    c1.plotly_chart(score_strip(zone_rank, METHOD_LABELS, picked, names), width="stretch", key="rankings_strip")
    if picked:
        c1.caption(f"selected: the zone's pick, {names.get(picked[0], picked[0])} ({picked[0]}).")
    agree = method_agreement(rankings, zone).rename(index=METHOD_LABELS, columns=METHOD_LABELS)
    c2.plotly_chart(agreement_heatmap(agree, f"Agreement in {zone} (Spearman)"), width="stretch")
    c2.caption("n/a: a method that gives every policy the same score here, so there is no ranking to compare.")
    with st.expander("Agreement between methods, mean over all zones"):
        mean_agree = method_agreement(rankings).rename(index=METHOD_LABELS, columns=METHOD_LABELS)
        st.plotly_chart(agreement_heatmap(mean_agree, "Mean Spearman over zones"), width="stretch")

    st.subheader(f"{zone}: evidence for each method's best policy")
    evidence = _evidence(zone_rank, methods, zone_logged_value(inputs, zone, options), names)
    st.dataframe(evidence, hide_index=True, width="stretch", key="rankings_evidence")
    st.caption(
        "Supported / weak: the rule the selection's pick is judged by (every score equal, effective sample size, "
        "coverage, and for IPW, SNIPW and GK the interval against the logged behaviour's own value), applied here "
        "to each method's best of the whole library."
    )
    if selection is not None:
        weak = sorted(z for z, zs in selection.zones.items() if zs.diagnostics.get("evidence") == "weak")
        if weak:
            from bsel.selection.evidence import EXPLORATION_ADVICE

            st.warning(
                f"The logs give weak evidence for the pick in {len(weak)} of {len(selection.zones)} zones "
                f"({', '.join(weak)}), as on the Overview and Selection pages: {EXPLORATION_ADVICE}."
            )
        else:
            st.success(f"The logs support the pick in all {len(selection.zones)} zones.")

    st.subheader("Diagnostics")
    st.caption(
        "Effective sample size: how many logged rows a score effectively rests on once each row is weighted by how "
        "likely the policy was to take the logged action; coverage: the share of the logged rows whose logged "
        "action lies close enough to the policy's own action to count. Low values mean the logs say little about "
        "that policy."
    )
    diag = _diagnostics(rankings)
    st.dataframe(diag[diag["zone"] == zone], hide_index=True, width="stretch")
    if (diag["distinct scores"] <= 1).any():
        ties = diag.loc[diag["distinct scores"] <= 1].groupby("method", sort=False)["zone"].nunique()
        n_zones = diag["zone"].nunique()
        st.info(
            "Some methods score every policy the same in some zones (nearly deterministic logs) and cannot rank "
            "there: "
            + ", ".join(f"{m} in {n} of the {n_zones} zones" for m, n in ties.items())
            + ". Logs recorded with exploration (the minimum fraction varied around the building's own value) help."
        )
    with st.expander("Diagnostics of all zones"):
        st.dataframe(diag, hide_index=True, width="stretch")
    _ground_truth(rankings, inputs.library, inputs.building.spec().key, options.reward, options.top_k)


with page_guard("Rankings"):
    _render()
