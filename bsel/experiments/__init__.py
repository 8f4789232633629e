"""Experiments: ground truth, sweeps and the thesis experiments, and the metrics that score a ranking."""

from bsel.experiments.metrics import ranking_metrics, regret_at_k, spearman

__all__ = ["ranking_metrics", "regret_at_k", "spearman"]
