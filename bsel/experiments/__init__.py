"""Research reproduction: ground truth, the seasonality study and the thesis experiments. It sits on top of the
product and imports it, never the other way round: validation, the verdict, the guard and rotation are
:mod:`bsel.validation`, the metrics that score a ranking (Spearman, Regret@k) :mod:`bsel.ope.metrics`, the
parallel execution :mod:`bsel.parallel`.

Names are imported on first use (``from bsel.experiments import ground_truth`` pulls in EnergyPlus and Ray only
then)."""

from __future__ import annotations

import importlib
from typing import Any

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

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'bsel.experiments' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"bsel.experiments.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
