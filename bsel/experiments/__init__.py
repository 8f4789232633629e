"""Research reproduction: ground truth, the seasonality study and the thesis experiments, and the metrics that
score a ranking. (Validation, the verdict, the guard, rotation and the parallel simulation of candidates on Ray
are product stages: :mod:`bsel.validation`.)

The metrics are imported eagerly; the rest is imported on first use (``from bsel.experiments import
ground_truth`` works, but ``import bsel.experiments.metrics`` does not pull in EnergyPlus, Ray or matplotlib)."""

from __future__ import annotations

import importlib
from typing import Any

from bsel.experiments.metrics import ranking_metrics, regret_at_k, spearman

_LAZY = {
    "GroundTruthResult": "ground_truth",
    "best_assignment": "ground_truth",
    "compare_protocols": "ground_truth",
    "ground_truth": "ground_truth",
    "metrics_table": "ground_truth",
    "ground_truth_summary": "ground_truth",
    "metrics_for_logs": "ground_truth",
    "stored_truth": "ground_truth",
    "summarize_metrics": "ground_truth",
    "SeasonalityBudget": "seasonality",
    "SeasonalityResult": "seasonality",
    "seasonality_study": "seasonality",
    "CreditStudy": "credit",
    "credit_study": "credit",
    "BUDGETS": "thesis",
    "ThesisBudget": "thesis",
    "run_thesis_experiments": "thesis",
}

__all__ = ["ranking_metrics", "regret_at_k", "spearman", *sorted(_LAZY)]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'bsel.experiments' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"bsel.experiments.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
