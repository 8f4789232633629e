"""The figures of the results document (PNG, matplotlib without a display); one function per figure, each taking
the part's table and the path to write."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from bsel.experiments.quoted import THESIS_RANKING, THESIS_TRANSFER_MWH
from bsel.ope.methods import METHOD_LABELS

__all__ = ["plot_exploration", "plot_headroom", "plot_ranking", "plot_retraining", "plot_seasonality", "plot_transfer"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_ranking(metrics: pd.DataFrame, path: Path) -> None:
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


def plot_transfer(transfer: pd.DataFrame, path: Path) -> None:
    """Change of HVAC energy against the default per controller and objective, one panel per building, with the
    thesis's episode-0 changes (its reward 3.1) beside the ``heating`` rows."""
    plt = _plt()
    buildings = list(dict.fromkeys(transfer["building"]))
    fig, axes = plt.subplots(1, len(buildings), figsize=(5 * len(buildings), 4.2), squeeze=False)
    for ax, b in zip(axes[0], buildings, strict=True):
        t = transfer[(transfer["building"] == b) & (transfer["controller"] != "Default")]
        labels = [f"{c}\n{o}" for c, o in zip(t["controller"], t["objective"], strict=True)]
        x = np.arange(len(labels))
        ax.bar(x - 0.2, 100 * t["change_total_kwh"].fillna(0.0), 0.4, label="bsel (this run)", color="tab:blue")
        th = THESIS_TRANSFER_MWH.get(b, {})
        ref = th.get("Default")
        thesis_vals = [
            100 * (th[c] - ref) / ref if o == "heating" and c in th and ref else np.nan
            for c, o in zip(t["controller"], t["objective"], strict=True)
        ]
        ax.bar(x + 0.2, thesis_vals, 0.4, label="thesis (episode 0)", color="tab:red", alpha=0.7)
        ax.axhline(0, color="black", lw=0.8)
        ax.set_xticks(x, labels, rotation=45, ha="right", fontsize=7)
        ax.set_ylabel("HVAC energy vs the default (%)")
        ax.set_title(f"{b}: {t['period'].iloc[0]}" if len(t) else b)
        ax.grid(alpha=0.3, axis="y")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_seasonality(rows: pd.DataFrame, path: Path) -> None:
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


def plot_headroom(rows: pd.DataFrame, path: Path) -> None:
    """Change of HVAC energy against the default per building and month, one bar per controller."""
    plt = _plt()
    groups = list(dict.fromkeys(zip(rows["building"], rows["period"], strict=True)))
    controllers = [c for c in dict.fromkeys(rows["controller"]) if c != "Default"]
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(groups)), 4))
    width = 0.8 / max(1, len(controllers))
    x = np.arange(len(groups))
    for i, c in enumerate(controllers):
        vals = [
            100
            * rows.loc[(rows["building"] == b) & (rows["period"] == p) & (rows["controller"] == c), "change_total_kwh"]
            .fillna(0.0)
            .sum()
            for b, p in groups
        ]
        ax.bar(x - 0.4 + width * (i + 0.5), vals, width, label=c)
    ax.axhline(0, color="black", lw=0.8)
    ax.set_xticks(x, [f"{b}\n{p}" for b, p in groups], fontsize=8)
    ax.set_ylabel("HVAC energy vs the default (%)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_exploration(metrics: pd.DataFrame, path: Path) -> None:
    """Mean Spearman over zones against the exploration band, one line per method, one panel per building and
    objective."""
    plt = _plt()
    panels = list(dict.fromkeys(zip(metrics["building"], metrics["objective"], strict=True)))
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.6), squeeze=False, sharey=True)
    for ax, (b, o) in zip(axes[0], panels, strict=True):
        m = metrics[(metrics["building"] == b) & (metrics["objective"] == o)]
        mean = m.groupby(["label", "band"], sort=False)["spearman"].mean().reset_index()
        for label in [x for x in METHOD_LABELS.values() if x in set(mean["label"])]:
            g = mean[mean["label"] == label].sort_values("band")
            ax.plot(g["band"], g["spearman"], marker="o", label=label)
        ax.axhline(0, color="black", lw=0.8)
        ax.set_title(f"{b}, {o}", fontsize=9)
        ax.set_xlabel("exploration band (fraction)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("mean Spearman over zones")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_retraining(curves: pd.DataFrame, path: Path, flat: dict[str, tuple[float, float | None]]) -> None:
    """Objective cost per episode, seeds' mean and range per method, one panel per building, with the default and
    the best fixed fraction (``flat``: building -> (default, best fixed or None)) as flat lines."""
    plt = _plt()
    buildings = list(dict.fromkeys(curves["building"]))
    fig, axes = plt.subplots(1, len(buildings), figsize=(5 * len(buildings), 3.8), squeeze=False)
    for ax, b in zip(axes[0], buildings, strict=True):
        c = curves[curves["building"] == b]
        for method, g in c.groupby("method", sort=False):
            stats = g.groupby("episode")["objective_cost"].agg(["mean", "min", "max"])
            ax.plot(stats.index, stats["mean"] / 1000, label=method)
            ax.fill_between(stats.index, stats["min"] / 1000, stats["max"] / 1000, alpha=0.2)
        default, fixed = flat[b]
        ax.axhline(default / 1000, color="black", ls="--", lw=1, label="default")
        if fixed is not None:
            ax.axhline(fixed / 1000, color="grey", ls=":", lw=1.5, label="best fixed fraction")
        ax.set_title(b)
        ax.set_xlabel("episode")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("objective cost (MWh-equivalent)")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
