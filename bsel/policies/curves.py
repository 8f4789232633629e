"""Retraining curves side by side: fine-tuned transfer against the references, with the flat lines.

Reads the run folders ``bsel finetune`` wrote (one per method and seed, each with ``curve.csv`` and
``finetune.json``) and summarises them the way the thesis's retraining figures are read: per method, the mean
over seeds of the objective's cost (energy plus the comfort weight times the discomfort, the quantity training
minimises) in the first 10 and the last 5 episodes, with the energy and discomfort behind it; the episode from
which a reference stays at or below the transfer curve (where the warm start's lead ends, if it does); and every
curve against the default controller and the best fixed fraction
(:func:`bsel.validation.baseline.fixed_fraction_baseline`) over the same period and objective.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from bsel.markdown import markdown_table

__all__ = ["RetrainingSummary", "load_curves", "summarise_curves"]

#: Episodes averaged at the start and at the end of the curves.
FIRST_EPISODES = 10
LAST_EPISODES = 5


def load_curves(folder: str | Path) -> pd.DataFrame:
    """Every run below ``folder`` (``*/curve.csv`` with its ``finetune.json``) as one long frame: ``method``,
    ``seed``, ``run``, ``start``, ``days``, ``objective`` and the curve's columns.

    Raises
    ------
    FileNotFoundError
        when ``folder`` holds no run.
    """
    frames = []
    for curve_path in sorted(Path(folder).glob("*/curve.csv")):
        meta_path = curve_path.parent / "finetune.json"
        if not meta_path.exists():
            continue
        meta = json.loads(meta_path.read_text())
        config = meta["config"]
        method = meta.get("method") or ("transfer" if config.get("warm_start", True) else "marl")
        frame = pd.read_csv(curve_path)
        frame.insert(0, "method", method)
        frame.insert(1, "seed", int(config["seed"]))
        frame.insert(2, "run", curve_path.parent.name)
        frame["start"], frame["days"], frame["objective"] = config["start"], int(config["days"]), config["objective"]
        frame["objective_cost"] = -frame["objective_value"]
        frames.append(frame)
    if not frames:
        raise FileNotFoundError(f"{folder}: no fine-tuning run (a folder with curve.csv and finetune.json)")
    return pd.concat(frames, ignore_index=True)


@dataclass(frozen=True)
class RetrainingSummary:
    """The curves' summary (see the module docstring).

    Attributes
    ----------
    table : one row per method: ``method, seeds, episodes, episode_0, first_mean, last_mean, last_energy,
        last_discomfort_kh, vs_default, vs_best_fixed, lead_ends`` (the objective's cost, kWh-equivalent, unless
        named otherwise; ``last_energy`` is the objective's energy alone; ``vs_*`` are relative changes of
        ``last_mean``; ``lead_ends`` is the first episode from which the method's mean curve stays at or below the
        transfer curve, ``None`` when it never does or for transfer itself; ``last_seed_min`` / ``last_seed_max``
        the lowest and highest seed's mean over the last episodes).
    mean_curves : ``episode`` x method, the seeds' mean cost.
    default, best_fixed : the flat lines' cost (``best_fixed`` ``None`` when no fixed fraction beats the
        default); ``best_fraction`` the fraction.
    """

    table: pd.DataFrame
    mean_curves: pd.DataFrame
    default: float
    best_fixed: float | None
    best_fraction: float | None

    def to_markdown(self) -> str:
        shown = self.table.copy()
        shown["last_seeds"] = [
            f"{lo:,.1f} .. {hi:,.1f}" if n > 1 else "-"
            for lo, hi, n in zip(shown["last_seed_min"], shown["last_seed_max"], shown["seeds"], strict=True)
        ]
        shown = shown.drop(columns=["last_seed_min", "last_seed_max"])
        for c in ("episode_0", "first_mean", "last_mean", "last_energy"):
            shown[c] = shown[c].map(lambda v: f"{v:,.1f}")
        shown["last_discomfort_kh"] = shown["last_discomfort_kh"].map(lambda v: f"{v:.2f}")
        for c in ("vs_default", "vs_best_fixed"):
            shown[c] = shown[c].map(lambda v: "n/a" if v is None or v != v else f"{100 * v:+.1f} %")
        shown["lead_ends"] = shown["lead_ends"].map(lambda v: "-" if v is None or v != v else str(int(v)))
        shown.columns = [
            "method",
            "seeds",
            "episodes",
            "episode 0",
            f"mean of episodes 1-{FIRST_EPISODES}",
            f"mean of the last {LAST_EPISODES}",
            "energy, last",
            "discomfort, last (K*h)",
            "last vs default",
            "last vs best fixed",
            "transfer's lead ends at episode",
            "last 5, range over seeds",
        ]
        fixed = (
            f"best fixed fraction {self.best_fraction:g}: {self.best_fixed:,.1f}"
            if self.best_fixed is not None
            else "no fixed fraction beats the default"
        )
        return (
            "Objective cost (energy + comfort weight x discomfort, kWh-equivalent), seeds' mean. "
            f"Flat lines: default controller {self.default:,.1f}; {fixed}.\n\n" + markdown_table(shown)
        )


def summarise_curves(curves: pd.DataFrame, baseline) -> RetrainingSummary:
    """Summarise :func:`load_curves`'s frame against a :class:`~bsel.validation.baseline.BaselineReport` of the
    same period and objective (its objective prices the flat lines)."""
    periods = curves[["start", "days", "objective"]].drop_duplicates()
    if len(periods) != 1:
        raise ValueError(f"the runs differ in period or objective: {periods.to_dict('records')}")
    start, days, name = periods.iloc[0]
    if (start, int(days), name) != (baseline.start, int(baseline.days), baseline.objective.name):
        raise ValueError(
            f"the runs cover {days} days from {start} for {name!r}; the baseline {baseline.days} days from "
            f"{baseline.start} for {baseline.objective.name!r}"
        )
    objective = baseline.objective
    default = -objective.value(baseline.default)
    best_fraction = baseline.best
    best_fixed = -objective.value(baseline.fixed[best_fraction]) if best_fraction is not None else None
    mean = curves.pivot_table(index="episode", columns="method", values="objective_cost", aggfunc="mean")
    rows = []
    for method, runs in curves.groupby("method", sort=False):
        per_episode = runs.groupby("episode")
        energy = per_episode["objective_cost"].mean()
        is_late = energy.index > energy.index.max() - LAST_EPISODES
        last_mean = float(energy[is_late].mean())
        late_rows = runs[runs["episode"] > energy.index.max() - LAST_EPISODES]
        per_seed = late_rows.groupby("seed")["objective_cost"].mean()
        rows.append(
            {
                "method": method,
                "seeds": int(runs["seed"].nunique()),
                "episodes": int(energy.index.max()),
                "episode_0": float(energy.loc[0]),
                "first_mean": float(energy[(energy.index >= 1) & (energy.index <= FIRST_EPISODES)].mean()),
                "last_mean": last_mean,
                "last_seed_min": float(per_seed.min()),
                "last_seed_max": float(per_seed.max()),
                "last_energy": float(per_episode["objective_energy"].mean()[is_late].mean()),
                "last_discomfort_kh": float(per_episode["discomfort_kh"].mean()[is_late].mean()),
                "vs_default": last_mean / default - 1.0,
                "vs_best_fixed": (last_mean / best_fixed - 1.0) if best_fixed else None,
                "lead_ends": _lead_ends(mean, method),
            }
        )
    order = {"transfer": 0, "marl": 1, "ws-ma": 2, "sarl": 3, "ws-sa": 4}
    table = pd.DataFrame(rows).sort_values("method", key=lambda s: s.map(order)).reset_index(drop=True)
    return RetrainingSummary(table, mean, default, best_fixed, best_fraction)


def _lead_ends(mean: pd.DataFrame, method: str) -> int | None:
    """First episode from which ``method``'s mean curve stays at or below transfer's (``None``: never)."""
    if method == "transfer" or "transfer" not in mean:
        return None
    both = mean[["transfer", method]].dropna()
    behind = (both[method] > both["transfer"]).to_numpy()
    if behind.all():
        return None
    last_behind = np.flatnonzero(behind)
    first = 0 if len(last_behind) == 0 else int(last_behind[-1]) + 1
    return int(both.index[first]) if first < len(both) else None
