"""What the Fine-tune page shows: the retraining curves against the flat lines, and the summary table in plain
words (pure functions of the fine-tuning task's result; no Streamlit here)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import pandas as pd
import plotly.graph_objects as go

from bsel.policies.curves import FIRST_EPISODES, LAST_EPISODES
from bsel.policies.finetune import METHODS

__all__ = ["METHOD_LABELS", "finetune_verdict", "retraining_figure", "summary_frame"]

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
    last = int(curves["episode"].max()) if len(curves) else 0
    fig.update_xaxes(tickmode="linear", tick0=0, dtick=max(1, -(-last // 10)), tickformat="d")
    fig.update_yaxes(tickformat=",.3~f", hoverformat=",.1f", exponentformat="none")
    return fig


def finetune_verdict(result: Mapping[str, Any]) -> tuple[bool, str]:
    """Whether the fine-tuned policies are an improvement by the page's rule, with the reason: the guard's check
    against the building's controller says so, and the fine-tuned policies' cost over their last episodes lies
    below the building's own controller and below the best fixed fraction where there is one (the flat lines)."""
    checked = result.get("validation") or {}
    verdict = (checked.get("guarded") or {}).get("verdict") or checked.get("verdict") or {}
    transfer = next((r for r in result.get("summary") or [] if r.get("method") == "transfer"), None)
    if transfer is None:
        return False, "the fine-tuned policies have no curve to judge"
    cost, default, fixed = float(transfer["last_mean"]), float(result["default"]), result.get("best_fixed")
    why = []
    if not verdict.get("improvement"):
        why.append("the guard's check against the building's controller finds no saving")
    if not cost < default:
        why.append(f"their cost {cost:,.1f} kWh-equivalent is not below the building's controller's {default:,.1f}")
    if fixed is not None and not cost < float(fixed):
        why.append(
            f"their cost {cost:,.1f} kWh-equivalent is not below the best fixed fraction's {float(fixed):,.1f} "
            f"({result.get('best_fraction'):g} in every zone)"
        )
    if why:
        return False, "; ".join(why)
    against = " and the best fixed fraction" if fixed is not None else ""
    return True, f"their cost {cost:,.1f} kWh-equivalent lies below the building's controller{against}"


def _window_labels(episodes: list[int]) -> tuple[str, str]:
    """Labels of the first and last windows of :func:`bsel.policies.curves.summarise_curves` for runs of
    ``episodes`` training episodes: "First 10 episodes" / "Last 5 episodes" only when that many exist."""
    if not episodes or min(episodes) != max(episodes):
        return f"Episodes 1-{FIRST_EPISODES} or fewer (mean)", f"Last {LAST_EPISODES} episodes or fewer (mean)"
    n = episodes[0]
    first = (
        f"First {FIRST_EPISODES} episodes (mean)"
        if n >= FIRST_EPISODES
        else ("Episode 1" if n == 1 else f"Episodes 1-{n} (mean)")
    )
    lo = n - LAST_EPISODES + 1
    last = f"Last {LAST_EPISODES} episodes (mean)" if lo >= 1 else f"Episodes 0-{n} (mean, before training included)"
    return first, last


def summary_frame(result: Mapping[str, Any]) -> pd.DataFrame:
    """The summary rows with plain column names; changes as percentages, "n/a" where there is no reference."""

    def pct(v) -> str:
        return "n/a" if v is None or v != v else f"{100 * v:+.1f} %"

    first, last = _window_labels([int(r["episodes"]) for r in result["summary"]])
    rows = []
    for r in result["summary"]:
        rows.append(
            {
                "Method": METHOD_LABELS.get(r["method"], r["method"]),
                "Seeds": r["seeds"],
                "Episodes": r["episodes"],
                "Before training (kWh-eq.)": round(r["episode_0"], 1),
                f"{first} (kWh-eq.)": round(r["first_mean"], 1),
                f"{last} (kWh-eq.)": round(r["last_mean"], 1),
                "Energy, same episodes (kWh)": round(r["last_energy"], 1),
                "Discomfort, same episodes (K*h, mean per zone)": round(r["last_discomfort_kh"], 2),
                "vs building's controller": pct(r["vs_default"]),
                "vs best fixed fraction": pct(r["vs_best_fixed"]),
            }
        )
    return pd.DataFrame(rows)
