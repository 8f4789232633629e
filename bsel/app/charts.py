"""Plotly figures of the pages (pure functions of frames and arrays; no Streamlit here)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
import plotly.express as px
import plotly.graph_objects as go

__all__ = [
    "CONTROLLER_COLORS",
    "agreement_heatmap",
    "building_energy_figure",
    "cluster_scatter",
    "cluster_sizes_bar",
    "elbow_figure",
    "kpi_comparison_bar",
    "log_zone_figure",
    "score_strip",
    "timeseries_figure",
    "zone_energy_bar",
]

#: Plotly number formats: values (bar labels, hovers) with thousands separated and a fixed number of decimals,
#: axis ticks without trailing zeros; never an SI prefix (plotly's default writes 0.122 kWh as "122m").
VALUE_FORMAT = ",.1f"
TICK_FORMAT = ",.3~f"
_LAYOUT = dict(margin=dict(l=10, r=10, t=40, b=10), legend=dict(orientation="h", y=-0.2))
#: One colour per controller on every chart that compares them (the Validation page's bars, zones and lines).
CONTROLLER_COLORS = {
    "default": "#7f7f7f",
    "selected": "#1f77b4",
    "guarded": "#2ca02c",
    "best fixed fraction": "#ff7f0e",
}


def _plain_numbers(fig: go.Figure, value_format: str = VALUE_FORMAT) -> go.Figure:
    """The y axis's ticks and hover values in plain numbers (:data:`TICK_FORMAT`, ``value_format``)."""
    fig.update_yaxes(tickformat=TICK_FORMAT, hoverformat=value_format, exponentformat="none")
    return fig


def log_zone_figure(zone_frame: pd.DataFrame, zone: str) -> go.Figure:
    """One zone's logs over time: temperatures, action and energies on three stacked panels."""
    from plotly.subplots import make_subplots

    fig = make_subplots(
        rows=3,
        cols=1,
        shared_xaxes=True,
        vertical_spacing=0.06,
        subplot_titles=("Temperatures (degC)", "Minimum air-flow fraction (logged action)", "Energy per step (kWh)"),
    )
    t = zone_frame["timestamp"]
    fig.add_trace(go.Scatter(x=t, y=zone_frame["zone_temp_c"], name="zone temperature", line=dict(width=1)), 1, 1)
    fig.add_trace(go.Scatter(x=t, y=zone_frame["outdoor_temp_c"], name="outdoor", line=dict(width=1)), 1, 1)
    for col, label in (("heating_setpoint_c", "heating setpoint"), ("cooling_setpoint_c", "cooling setpoint")):
        if col in zone_frame:
            fig.add_trace(go.Scatter(x=t, y=zone_frame[col], name=label, line=dict(width=1, dash="dot")), 1, 1)
    fig.add_trace(go.Scatter(x=t, y=zone_frame["action"], name="action", line=dict(width=1, shape="hv")), 2, 1)
    fig.add_trace(go.Scatter(x=t, y=zone_frame["reheat_kwh"], name="reheat", line=dict(width=1)), 3, 1)
    fig.add_trace(go.Scatter(x=t, y=zone_frame["cooling_kwh"], name="loop cooling", line=dict(width=1)), 3, 1)
    fig.update_layout(height=620, title=f"Logs of {zone}", **_LAYOUT)
    return _plain_numbers(fig, ",.3f")


def elbow_figure(k_range: Sequence[int], inertia: Sequence[float], k: int, k_source: str = "") -> go.Figure:
    """K-Means inertia (the spread of the policies within their clusters: the sum of their squared distances to
    their cluster's centre) over k, with the chosen k marked."""
    fig = go.Figure(go.Scatter(x=list(k_range), y=list(inertia), mode="lines+markers", name="spread"))
    if k in list(k_range):
        y = list(inertia)[list(k_range).index(k)]
        fig.add_trace(go.Scatter(x=[k], y=[y], mode="markers", marker=dict(size=14, symbol="star"), name=f"k = {k}"))
    fig.add_vline(x=k, line_dash="dot")
    fig.update_layout(
        title=f"Elbow curve (chosen k = {k}{', ' + k_source if k_source else ''})",
        xaxis_title="number of clusters k",
        yaxis_title="spread of the policies within their clusters",
        height=360,
        **_LAYOUT,
    )
    return fig


def cluster_scatter(frame: pd.DataFrame, *, centroids: np.ndarray | None = None, title: str = "") -> go.Figure:
    """2-D projection of the policy features coloured by cluster.

    ``frame``: columns ``pc1, pc2, cluster, policy_id`` and optionally ``policy`` (its plain label), ``variant``,
    ``diversity weight``, ``seed`` and ``role``. The axes are the first two principal components, named in words.
    """
    f = frame.copy()
    f["cluster"] = f["cluster"].astype(str)
    symbol = None
    if "role" in f:
        symbol = "role"
    fig = px.scatter(
        f,
        x="pc1",
        y="pc2",
        color="cluster",
        symbol=symbol,
        hover_data=[c for c in ("policy", "policy_id", "variant", "diversity weight", "seed", "role") if c in f],
        title=title or "Policies by their actions at the feature states",
    )
    if centroids is not None and len(centroids):
        fig.add_trace(
            go.Scatter(
                x=centroids[:, 0],
                y=centroids[:, 1],
                mode="markers",
                marker=dict(symbol="x", size=12, color="black"),
                name="centroids",
            )
        )
    fig.update_layout(
        height=440,
        xaxis_title="the direction in which the policies' actions differ most",
        yaxis_title="the next such direction, across the first",
        **_LAYOUT,
    )
    return fig


def cluster_sizes_bar(sizes: Sequence[int], top_cluster: int | None = None) -> go.Figure:
    colors = ["#d62728" if i == top_cluster else "#1f77b4" for i in range(len(sizes))]
    fig = go.Figure(go.Bar(x=[str(i) for i in range(len(sizes))], y=list(sizes), marker_color=colors))
    fig.update_layout(
        title="Cluster sizes (red: kept cluster)", xaxis_title="cluster", yaxis_title="policies", height=300, **_LAYOUT
    )
    return fig


def score_strip(
    scores: pd.DataFrame,
    labels: dict[str, str],
    highlight: Sequence[str] = (),
    policy_names: dict[str, str] | None = None,
) -> go.Figure:
    """Per method, the scores of all policies of one zone (normalised to 0-1 per method for comparability); the
    policies of ``highlight`` (the zone's pick) in the legend as "selected", the others as "other". A method that
    gives every policy the same score is left out (it cannot rank).

    ``scores``: columns ``method, policy_id, score``; ``policy_names``: policy id -> plain label for the hover.
    """
    f = scores.copy()
    g = f.groupby("method")["score"]
    lo, hi = g.transform("min"), g.transform("max")
    ranks = hi > lo
    f, lo, hi = f[ranks], lo[ranks], hi[ranks]
    f["scaled score"] = (f["score"] - lo) / (hi - lo)
    f["method"] = f["method"].map(lambda m: labels.get(m, m))
    f["policy"] = f["policy_id"].map(lambda p: (policy_names or {}).get(p, p))
    f["pick"] = np.where(f["policy_id"].isin(list(highlight)), "selected", "other")
    fig = px.strip(
        f.sort_values("pick", ascending=True),  # "other" first: the selected policy is drawn on top
        x="method",
        y="scaled score",
        color="pick",
        color_discrete_map={"selected": "#d62728", "other": "#1f77b4"},
        category_orders={"pick": ["selected", "other"]},
        hover_data={"policy": True, "policy_id": True, "score": ":.4g", "pick": False},
        labels={"pick": ""},
    )
    fig.update_traces(selector=dict(name="selected"), marker=dict(size=12, symbol="star"))
    fig.update_layout(
        title="Scores of all policies per method, scaled from 0 (lowest score in this zone) to 1 (highest)",
        height=380,
        **_LAYOUT,
    )
    return fig


def agreement_heatmap(matrix: pd.DataFrame, title: str = "Spearman rank correlation between methods") -> go.Figure:
    """Rank correlation between methods, -1 ... 1; a pair without a ranking to compare reads "n/a"."""
    values = matrix.to_numpy(dtype=float)
    labels = np.where(np.isfinite(values), np.vectorize(lambda v: f"{v:.2f}")(np.nan_to_num(values)), "n/a")
    fig = go.Figure(
        go.Heatmap(
            z=matrix.to_numpy(dtype=float),
            x=list(matrix.columns),
            y=list(matrix.index),
            zmin=-1,
            zmax=1,
            colorscale="RdBu",
            text=labels,
            texttemplate="%{text}",
            hovertemplate="%{y} vs %{x}: %{text}<extra></extra>",
        )
    )
    fig.update_yaxes(autorange="reversed")  # diagonal from top left, rows in the order of the columns
    fig.update_layout(title=title, height=380, **_LAYOUT)
    return fig


def kpi_comparison_bar(
    kpis: pd.DataFrame, columns: Sequence[str], title: str, y_title: str = "", number_format: str = VALUE_FORMAT
) -> go.Figure:
    """Grouped bars of KPI columns, one group per KPI and one colour per controller (``kpis`` has a
    ``controller`` column; colours of :data:`CONTROLLER_COLORS`); bar labels and hovers in ``number_format``."""
    long = kpis.melt(id_vars=["controller"], value_vars=[c for c in columns if c in kpis], var_name="kpi")
    fig = px.bar(
        long,
        x="kpi",
        y="value",
        color="controller",
        barmode="group",
        title=title,
        color_discrete_map=CONTROLLER_COLORS,
        text_auto=number_format,
    )
    fig.update_layout(height=400, xaxis_title="", yaxis_title=y_title, **_LAYOUT)
    return _plain_numbers(fig, number_format)


def zone_energy_bar(zones: pd.DataFrame, value: str, title: str) -> go.Figure:
    """Per-zone bars of one zone-result column, one colour per controller (:data:`CONTROLLER_COLORS`)."""
    fig = px.bar(
        zones, x="zone", y=value, color="controller", barmode="group", title=title, color_discrete_map=CONTROLLER_COLORS
    )
    fig.update_layout(height=400, **_LAYOUT)
    return _plain_numbers(fig, ",.2f")


def building_energy_figure(series: pd.DataFrame, period: str, title: str) -> go.Figure:
    """The building's HVAC energy per ``period`` ("hour" or "day"), bars grouped by controller.

    ``series``: columns ``timestamp`` (start of the period), ``controller`` and ``hvac_kwh`` (kWh in the period).
    """
    fig = go.Figure()
    for controller, part in series.groupby("controller", sort=False):
        fig.add_trace(
            go.Bar(
                x=part["timestamp"],
                y=part["hvac_kwh"],
                name=str(controller),
                marker_color=CONTROLLER_COLORS.get(str(controller)),
            )
        )
    fig.update_layout(
        title=title,
        barmode="group",
        height=380,
        yaxis_title=f"kWh per {period}",
        xaxis=dict(tickformat="%H:%M\n%d %b" if period == "hour" else "%d %b"),
        **_LAYOUT,
    )
    return _plain_numbers(fig, ",.2f")


def timeseries_figure(series: pd.DataFrame, columns: Sequence[str], title: str) -> go.Figure:
    """Lines over time, one per (column, controller), coloured by controller (:data:`CONTROLLER_COLORS`);
    ``series`` has ``timestamp`` and ``controller``."""
    fig = go.Figure()
    dashes = ("solid", "dot", "dash", "dashdot")
    for controller, part in series.groupby("controller", sort=False):
        for i, col in enumerate(columns):
            if col in part:
                fig.add_trace(
                    go.Scatter(
                        x=part["timestamp"],
                        y=part[col],
                        name=str(controller) if len(columns) == 1 else f"{col} ({controller})",
                        mode="lines",
                        line=dict(width=1.5, color=CONTROLLER_COLORS.get(str(controller)), dash=dashes[i % 4]),
                    )
                )
    fig.update_layout(title=title, height=380, **_LAYOUT)
    return _plain_numbers(fig, ",.2f")
