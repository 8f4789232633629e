"""The evidence the logs give a zone's pick: the weak-evidence rule (effective sample size, coverage, ties, the
interval against the logged behaviour), and for an anchored pick, how far its actions lie from the anchor. Every
layer that says "weak evidence" (the selection, ``bsel select``, the app's pages) takes it from here."""

from __future__ import annotations

import math

import numpy as np

from bsel.policies.bank import PolicyBank

__all__ = [
    "ANCHOR_METHOD",
    "ANCHOR_TOLERANCE",
    "EXPLORATION_ADVICE",
    "WEAK_COVERAGE",
    "WEAK_ESS_SHARE",
    "anchor_distances",
    "anchor_evidence",
    "logged_value",
    "pick_evidence",
    "sample_reasons",
    "score_evidence",
]

#: Estimators whose score is a value of the policy (with an interval to hold against the logged behaviour's own).
VALUE_METHODS = ("ipw", "snipw", "gk")

#: Below this share of the zone's rows as effective sample size, or this coverage, the logs barely inform the pick.
WEAK_ESS_SHARE = 0.05
WEAK_COVERAGE = 0.5
#: What to do when the evidence is weak.
EXPLORATION_ADVICE = (
    "log these zones with exploration before trusting the pick (vary the minimum fraction randomly in a band of "
    "about +-0.1 around the building's own value for two weeks), or check the pick in simulation (validation "
    "with the guard)"
)


def sample_reasons(ess: float, rows: int, coverage: float) -> list[str]:
    """The weak-evidence rule on one pick's sample: why its ``ess`` (effective sample size) of ``rows`` logged rows
    and its ``coverage`` of the logged actions barely inform it (under :data:`WEAK_ESS_SHARE` of the rows, under
    :data:`WEAK_COVERAGE`); empty when they do, or for a value not computed (NaN). The selection
    (:func:`pick_evidence`) and the app's Rankings page both judge by it."""
    reasons = []
    n = max(int(rows), 1)
    if math.isfinite(ess) and ess / n < WEAK_ESS_SHARE:
        reasons.append(f"effective sample size {ess:.1f} of {int(rows)} rows ({100 * ess / n:.1f} %)")
    if math.isfinite(coverage) and coverage < WEAK_COVERAGE:
        reasons.append(f"the pick covers {100 * coverage:.0f} % of the logged actions")
    return reasons


#: Step 5's name for the anchored ranking (:attr:`SelectionConfig.anchor`).
ANCHOR_METHOD = "anchor"
#: An anchored pick whose actions lie further than this from the anchor on average (fraction of the maximum
#: flow) does not act like it: the library holds no such policy for the zone.
ANCHOR_TOLERANCE = 0.02


def anchor_distances(bank: PolicyBank, states: np.ndarray, anchor: float) -> np.ndarray:
    """``[P]`` mean ``|a_p(s) - anchor|`` of each policy's deterministic action over ``states [N, 6]``."""
    import torch

    if len(states) == 0:
        raise ValueError("no logged step to compare the policies with the anchor on")
    with torch.no_grad():
        actions = bank.deterministic_action(torch.as_tensor(np.asarray(states), dtype=torch.float32)).numpy()
    return np.abs(actions.astype(np.float64) - anchor).mean(1)


def anchor_evidence(anchor: float, distance: float) -> tuple[str, list[str]]:
    """Whether an anchored pick acts like its anchor (within :data:`ANCHOR_TOLERANCE`)."""
    if distance <= ANCHOR_TOLERANCE:
        return "supported", []
    return "weak", [
        f"the policy nearest the anchor {anchor:g} acts {distance:.3f} away from it on average over the logged "
        "steps: the library holds no policy like it for this zone"
    ]


def logged_value(data, reward: str) -> float:
    """The logged behaviour's own value on a zone's OPE data: the mean logged reward (NaN without rows)."""
    if not len(data):
        return float("nan")
    from bsel.ope.rewards import compute_rewards

    return float(np.mean(compute_rewards(data, reward)))


def score_evidence(
    method: str,
    scores,
    ess: float,
    rows: int,
    coverage: float,
    ci_low: float = float("nan"),
    ci_high: float = float("nan"),
    logged: float = float("nan"),
) -> tuple[str, list[str]]:
    """Whether a method's best policy among its candidates is supported: ``("supported" | "weak", reasons)``.

    Weak when the method gives every candidate (``scores``) the same score (the best is a tie-break), by
    :func:`sample_reasons` on the best's ``ess`` of ``rows`` and its ``coverage``, or, for a value estimator
    (:data:`VALUE_METHODS`), when the best's interval ``ci_low .. ci_high`` does not lie above ``logged``, the
    logged behaviour's own value (:func:`logged_value`). The selection's pick (:func:`pick_evidence`) and the
    app's Rankings page judge by it."""
    reasons = []
    finite = np.asarray(scores, dtype=float)
    finite = finite[np.isfinite(finite)]
    if finite.size > 1 and np.ptp(finite) == 0:
        reasons.append(f"{method} gives every candidate the same score: the pick is a tie-break")
    reasons += sample_reasons(ess, rows, coverage)
    if method in VALUE_METHODS and math.isfinite(ci_low) and math.isfinite(logged) and ci_low <= logged:
        reasons.append(
            f"its interval ({ci_low:.4g} .. {ci_high:.4g}) does not lie above the logged behaviour's own value "
            f"{logged:.4g}"
        )
    return ("weak" if reasons else "supported"), reasons


def pick_evidence(data, config, best, cluster_scores, member_scores, step5_method: str) -> tuple[str, list[str]]:
    """Whether the zone's logs support its pick: ``("supported" | "weak", reasons)``.

    Weak when step 3's method cannot tell the clusters apart (every score equal: the kept cluster is a
    tie-break), or by :func:`score_evidence` of the step-5 method on the kept cluster's members: every score
    equal, the pick's effective sample size under :data:`WEAK_ESS_SHARE` of the rows or its coverage of the
    logged actions under :data:`WEAK_COVERAGE`, or, for a value estimator, its confidence interval not above the
    logged behaviour's own value (no evidence of a gain over what the building already does).
    """
    reasons = []
    finite = np.asarray(cluster_scores, dtype=float)
    finite = finite[np.isfinite(finite)]
    if finite.size > 1 and np.ptp(finite) == 0:
        reasons.append(f"{config.step3_method} gives every cluster the same score: the kept cluster is a tie-break")
    needs_logged = step5_method in VALUE_METHODS and math.isfinite(best.ci_low)
    logged = logged_value(data, config.reward) if needs_logged else float("nan")
    _, step5 = score_evidence(
        step5_method, member_scores, best.ess, len(data), best.coverage, best.ci_low, best.ci_high, logged
    )
    reasons += step5
    return ("weak" if reasons else "supported"), reasons
