"""What the Fine-tune page shows: the retraining curves against the flat lines, and the summary table in plain
words (pure functions of the fine-tuning task's result; no Streamlit here)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import pandas as pd
import plotly.graph_objects as go

from bsel.policies.finetune import METHODS

__all__ = ["METHOD_LABELS", "retraining_figure", "summary_frame"]

#: Method -> the name an engineer reads.
METHOD_LABELS = {
    "transfer": "Selected policies, fine-tuned",
    "marl": "Per-zone agents from scratch",
    "ws-ma": "Per-zone agents cloned from the logs",
    "sarl": "One agent for all zones from scratch",
    "ws-sa": "One agent cloned from the logs",
}


def retraining_figure(result: Mapping[str, Any]) -> go.Figure:
    """Objective cost per episode (seeds' mean) of every method, with the default controller and the best fixed
    fraction as flat lines."""
    curves = pd.DataFrame(result["mean_curves"])
    fig = go.Figure()
    for method in [m for m in METHODS if m in curves]:
        fig.add_trace(
            go.Scatter(x=curves["episode"], y=curves[method], mode="lines+markers", name=METHOD_LABELS[method])
        )
    fig.add_hline(y=result["default"], line_dash="dash", line_color="#666", annotation_text="building's own controller")
    if result.get("best_fixed") is not None:
        fig.add_hline(
            y=result["best_fixed"],
            line_dash="dot",
            line_color="#2a9d8f",
            annotation_text=f"best fixed fraction ({result['best_fraction']:g} in every zone)",
        )
    fig.update_layout(
        title="Objective cost per training episode (energy + comfort penalty, kWh-equivalent)",
        xaxis_title="episode (0 = before any training)",
        yaxis_title="kWh-equivalent",
        margin=dict(l=10, r=10, t=40, b=10),
        legend=dict(orientation="h", y=-0.25),
    )
    return fig


def summary_frame(result: Mapping[str, Any]) -> pd.DataFrame:
    """The summary rows with plain column names; changes as percentages, "n/a" where there is no reference."""

    def pct(v) -> str:
        return "n/a" if v is None or v != v else f"{100 * v:+.1f} %"

    rows = []
    for r in result["summary"]:
        rows.append(
            {
                "Method": METHOD_LABELS.get(r["method"], r["method"]),
                "Seeds": r["seeds"],
                "Episodes": r["episodes"],
                "Before training": round(r["episode_0"], 1),
                "First 10 episodes (mean)": round(r["first_mean"], 1),
                "Last 5 episodes (mean)": round(r["last_mean"], 1),
                "Energy, last 5 (kWh)": round(r["last_energy"], 1),
                "Discomfort, last 5 (K*h, mean per zone)": round(r["last_discomfort_kh"], 2),
                "vs building's controller": pct(r["vs_default"]),
                "vs best fixed fraction": pct(r["vs_best_fixed"]),
            }
        )
    return pd.DataFrame(rows)
