"""Options of the clustering + two-step selection (METHOD.md 5), as one frozen dataclass.

The CLI and the Streamlit pages build a :class:`SelectionConfig` and pass it to :func:`bsel.selection.select`;
nothing in :mod:`bsel.selection` reads argv or the environment. Every field is written to the selection JSON
(``"options"``) so that a selection can be reproduced from its file.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from bsel.objective import DEFAULT_OBJECTIVE, OBJECTIVES, canonical_objective_name
from bsel.ope.methods import METHODS
from bsel.spaces import ACTION_HIGH, ACTION_LOW

__all__ = [
    "AUTO_CHOICES",
    "AUTO_METHOD",
    "AUTO_RULE",
    "EXPLORING_BAND",
    "EXPLORING_DISTINCT",
    "REWARDS",
    "STEP5_CHOICES",
    "SelectionConfig",
    "auto_step5_method",
    "exploration_band",
]

#: Objectives a selection can score by (one home: :data:`bsel.objective.OBJECTIVES`).
REWARDS: tuple[str, ...] = OBJECTIVES

#: Step-5 method chosen per zone from its logs (:func:`auto_step5_method`).
AUTO_METHOD = "auto"
#: What step 5 accepts: an OPE method or :data:`AUTO_METHOD`.
STEP5_CHOICES: tuple[str, ...] = (*METHODS, AUTO_METHOD)
#: A zone's logs count as exploring when the band their actions span, :func:`exploration_band`, is at least this
#: (fraction of the maximum flow) ...
EXPLORING_BAND = 0.075
#: ... and they hold at least this many distinct actions (a building's own controller logs one or a few).
EXPLORING_DISTINCT = 20


#: How an ``"auto"`` step-5 method chooses (recorded in each zone's diagnostics).
AUTO_RULE = (
    f"auto: SNIPW when the zone's logged actions span a band of at least +-{EXPLORING_BAND:g} (sqrt(3) x their "
    f"standard deviation) with at least {EXPLORING_DISTINCT} distinct values, else SNIP*"
)
#: The methods the auto rule chooses between.
AUTO_CHOICES: tuple[str, ...] = ("snip", "snipw")


def exploration_band(action_std: float) -> float:
    """The half-width of the uniform band around a fixed fraction whose standard deviation is ``action_std``:
    ``sqrt(3) * std`` (``bsel logs generate --explore B`` gives about ``B``)."""
    return 3.0**0.5 * float(action_std)


def auto_step5_method(action_std: float, distinct: int) -> str:
    """Step-5 method for a zone whose logged actions have standard deviation ``action_std`` and ``distinct`` values.

    The rule follows the ranking study of docs/THESIS_RESULTS.md (section 2, Regret@1 of the top pick per exploration
    band): on a building's own logs and on logs exploring about +-0.05, SNIP* (``snip``) picks best within the
    top cluster, IPW and SNIPW have nothing to weigh; on logs exploring +-0.1 or more, SNIPW (``snipw``) picks
    better than SNIP*. The threshold :data:`EXPLORING_BAND` lies between the bands the study measured.
    """
    exploring = int(distinct) >= EXPLORING_DISTINCT and exploration_band(action_std) >= EXPLORING_BAND
    return AUTO_CHOICES[1] if exploring else AUTO_CHOICES[0]


@dataclass(frozen=True)
class SelectionConfig:
    """Options of the per-zone clustering and two-step selection (thesis 4.3.1; defaults in brackets).

    Build it with keyword arguments; it is validated on construction. :meth:`to_dict` / :meth:`from_dict` give
    the JSON form stored in the selection file.
    """

    step3_method: str = "gk"
    """The OPE method of step 3, ranking the clusters by the mean score of their representatives [gk]."""

    step5_method: str = AUTO_METHOD
    """The OPE method of step 5, ranking the members of the top cluster, or ``"auto"``: per zone from its logs,
    SNIP* on logs without exploration and SNIPW on logs that explore (:func:`auto_step5_method`) [auto]."""

    reward: str = DEFAULT_OBJECTIVE
    """The objective the estimators score (:mod:`bsel.objective`): ``"site"`` by default; the thesis rewards
    ``"heating"`` (3.1) and ``"heating+cooling"`` (3.2) for reproducing the thesis."""

    top_k: int = 5
    """Length of the ranked list kept for each zone (the top-k of the top cluster; shorter if it has fewer)."""

    n_states: int = 10
    """m, the length of a policy's feature vector: deterministic actions at m-1 pooled library states plus the
    target zone's initial logged state [10]."""

    n_representatives: int = 5
    """n, representatives per cluster: the member nearest its own centroid plus n-1 members drawn at random
    (seeded); all members when the cluster has n or fewer [5]."""

    k_clusters: int | None = None
    """Number of K-Means clusters; ``None`` picks it by the elbow of inertia over ``k_min..k_max`` [None]."""

    k_min: int = 2
    """Smallest k tried by the elbow search [2]."""

    k_max: int = 15
    """Largest k tried by the elbow search (bounded by the number of policies - 1 and of distinct features) [15]."""

    elbow_on: str = "inertia"
    """Curve the elbow is looked for on: ``"inertia"`` (the usual elbow) or ``"log_inertia"`` (every drop weighed
    by its ratio; finds the last of many tight clusters that raw inertia can miss) [inertia]."""

    kmeans_n_init: int = 10
    """K-Means restarts (scikit-learn ``n_init``; the best inertia is kept) [10]."""

    seed: int = 0
    """The one seed: the pooled-state sample, K-Means, the random representatives and the OPE bootstrap [0]."""

    include_hvac_off: bool = False
    """Also score steps in which the air loop was off (they carry no information on the action) [False]."""

    n_bootstrap: int = 200
    """Bootstrap resamples for the estimators' confidence intervals (``ci_low``/``ci_high``) [200]."""

    bandwidth: float = 0.3
    """GK kernel bandwidth h, in action units (fraction of air flow); passed as ``bandwidth`` to ``gk`` [0.3]."""

    anchor: float | None = None
    """A minimum fraction the pick should act like, normally the best fixed fraction that ``bsel baseline``
    simulated for the target building. With it, step 5 ranks every policy of the library (not only the top
    cluster's) by how far its deterministic actions lie from ``anchor`` on the zone's logged steps, nearest
    first; steps 1-3 are kept for display. Logs of a building's own constant setting cannot tell which of two
    other behaviours saves more; the simulated reference can, and the policies that act like it carry its saving
    into validation, which judges them [None: the two OPE steps]."""

    step3_options: Mapping[str, Any] = field(default_factory=dict)
    """Further keyword options for the step-3 method, passed unchanged to :func:`bsel.ope.score_policies` (JSON
    values)."""

    step5_options: Mapping[str, Any] = field(default_factory=dict)
    """Further keyword options for the step-5 method, passed unchanged to :func:`bsel.ope.score_policies` (JSON
    values)."""

    def __post_init__(self) -> None:
        for name, choices in (("step3_method", METHODS), ("step5_method", STEP5_CHOICES)):
            value = getattr(self, name)
            if value not in choices:
                raise ValueError(f"{name} must be one of {', '.join(choices)}; got {value!r}")
        if self.elbow_on not in ("inertia", "log_inertia"):
            raise ValueError(f"elbow_on must be 'inertia' or 'log_inertia'; got {self.elbow_on!r}")
        object.__setattr__(self, "reward", canonical_objective_name(self.reward))  # "3.1" -> "heating"
        for name, low in (
            ("top_k", 1),
            ("n_states", 1),
            ("n_representatives", 1),
            ("k_min", 1),
            ("k_max", 1),
            ("kmeans_n_init", 1),
            ("n_bootstrap", 0),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}; got {value!r}")
        if self.k_min > self.k_max:
            raise ValueError(f"k_min ({self.k_min}) must not exceed k_max ({self.k_max})")
        if self.k_clusters is not None and (
            isinstance(self.k_clusters, bool) or not isinstance(self.k_clusters, int) or self.k_clusters < 1
        ):
            raise ValueError(f"k_clusters must be None or an integer >= 1; got {self.k_clusters!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0; got {self.seed!r}")
        if not self.bandwidth > 0:
            raise ValueError(f"bandwidth must be > 0; got {self.bandwidth!r}")
        if self.anchor is not None:
            if isinstance(self.anchor, bool) or not ACTION_LOW <= float(self.anchor) <= ACTION_HIGH:
                raise ValueError(
                    f"anchor must be a minimum fraction in [{ACTION_LOW}, {ACTION_HIGH}]; got {self.anchor!r}"
                )
            object.__setattr__(self, "anchor", float(self.anchor))
        for name in ("step3_options", "step5_options"):
            value = getattr(self, name)
            if not isinstance(value, Mapping):
                raise ValueError(f"{name} must be a mapping of keyword options; got {type(value).__name__}")
            # a private copy, so that a caller mutating its dict cannot change a frozen config
            object.__setattr__(self, name, dict(value))

    def __hash__(self) -> int:  # the option dicts are not hashable; hash the JSON form instead
        return hash(json.dumps(self.to_dict(), sort_keys=True, default=str))

    # -- OPE keyword options -----------------------------------------------------------------------------------
    def _estimator_options(self, method: str, steps: tuple[int, ...]) -> dict[str, Any]:
        """The one place the estimators' keyword options are built: ``bandwidth`` for ``gk``, then the options of
        each step in ``steps`` whose method is ``method`` (for an ``"auto"`` step 5: either method it chooses)."""
        opts: dict[str, Any] = {}
        if method == "gk":
            opts["bandwidth"] = float(self.bandwidth)
        for step in steps:
            step_method = self.step3_method if step == 3 else self.step5_method
            auto_choice = step == 5 and step_method == AUTO_METHOD and method in AUTO_CHOICES
            if method == step_method or auto_choice:
                opts.update(self.step3_options if step == 3 else self.step5_options)
        return opts

    def options_for(self, step: int, method: str | None = None) -> dict[str, Any]:
        """Keyword options for :func:`bsel.ope.score_policies` in step 3 or step 5 (``method``:
        the zone's method when the step-5 method is ``"auto"``)."""
        if step not in (3, 5):
            raise ValueError(f"step must be 3 or 5; got {step!r}")
        if method is None:
            method = self.step3_method if step == 3 else self.step5_method
        return self._estimator_options(method, (step,))

    def step5_for(self, action_std: float, distinct: int) -> str:
        """Step-5 method for a zone with these logged actions: :attr:`step5_method`, or the auto rule's choice."""
        if self.step5_method == AUTO_METHOD:
            return auto_step5_method(action_std, distinct)
        return self.step5_method

    def method_options(self, method: str) -> dict[str, Any]:
        """Keyword options for ``method`` outside the two steps (:func:`bsel.selection.rank_all`): ``bandwidth``
        for ``gk``, plus ``step3_options`` if it is the step-3 method and ``step5_options`` if it is the step-5
        method."""
        return self._estimator_options(method, (3, 5))

    # -- JSON form ---------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Every field, JSON-serialisable (the ``"options"`` of a selection file)."""
        out = dataclasses.asdict(self)
        out["step3_options"] = dict(self.step3_options)
        out["step5_options"] = dict(self.step5_options)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SelectionConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error (a file written by another bsel version)."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown selection options {unknown}; known: {sorted(names)}")
        return cls(**dict(data))
