"""Offline policy evaluation of a policy bank on one zone's logs (METHOD.md 3-4).

Five methods, all "higher score = better policy": IPW and SNIPW on Freedman-Diaconis-binned actions
(:mod:`~bsel.ope.ipw`), kernelized IPW "GK" (:mod:`~bsel.ope.kernel`), and the gradient proxies GN* and SNIP*
(:mod:`~bsel.ope.gradient`). :func:`score_policies` / :func:`rank_zone` (:mod:`~bsel.ope.api`) score a whole
:class:`~bsel.policies.bank.PolicyBank` at once; the estimator classes also work on plain arrays.
"""

from bsel.ope.api import DEFAULT_OPTIONS, bin_log_mass, rank_zone, rank_zones, score_methods, score_policies
from bsel.ope.base import DIAGNOSTIC_COLUMNS, OPEResult, bootstrap_counts, effective_sample_size, rank_order, ranks
from bsel.ope.behaviour import BehaviourModel, freedman_diaconis_edges
from bsel.ope.gradient import GradientProxy, GradientScores, actor_means, normalised_returns
from bsel.ope.ipw import InverseProbabilityWeighting, SelfNormalizedInverseProbabilityWeighting
from bsel.ope.kernel import KernelizedIPW
from bsel.ope.methods import METHOD_LABELS, METHODS, canonical_method, method_label
from bsel.ope.rewards import REWARDS, compute_rewards

__all__ = [
    "DEFAULT_OPTIONS",
    "DIAGNOSTIC_COLUMNS",
    "METHODS",
    "METHOD_LABELS",
    "REWARDS",
    "BehaviourModel",
    "GradientProxy",
    "GradientScores",
    "InverseProbabilityWeighting",
    "KernelizedIPW",
    "OPEResult",
    "SelfNormalizedInverseProbabilityWeighting",
    "actor_means",
    "bin_log_mass",
    "bootstrap_counts",
    "canonical_method",
    "compute_rewards",
    "effective_sample_size",
    "freedman_diaconis_edges",
    "method_label",
    "normalised_returns",
    "rank_order",
    "rank_zone",
    "rank_zones",
    "ranks",
    "score_methods",
    "score_policies",
]
