"""Clustering and two-step policy selection (METHOD.md 5) and the deployment export.

``select(library, logs, config)`` picks a policy per zone and returns a :class:`Selection` (``to_json`` writes
the ``bsel-selection/1`` file); an :class:`Assignment` is a per-zone assignment without a selection's evidence
(e.g. the best policies by ground truth); ``rank_all`` ranks the whole library with one estimator or several;
``export_selection`` writes the chosen policies as ONNX models in a zip.
"""

from bsel.selection.assignment import Assignment
from bsel.selection.cluster_ranking import zone_rng
from bsel.selection.clustering import (
    ELBOW_CURVES,
    ClusteringResult,
    cluster_policies,
    elbow_k,
    inertia_curve,
    nearest_to_own_centroid,
    pick_representatives,
)
from bsel.selection.config import REWARDS, SelectionConfig
from bsel.selection.export import EXPORT_FORMAT, DeployedPolicy, export_selection, policy_to_onnx
from bsel.selection.features import feature_states, initial_state, policy_features, pooled_feature_states
from bsel.selection.ranking import rank_all
from bsel.selection.records import SELECTION_FORMAT, RankedPolicy, Selection, ZoneSelection
from bsel.selection.scoring import Scorer
from bsel.selection.two_step import select, select_zone

__all__ = [
    "Assignment",
    "ELBOW_CURVES",
    "EXPORT_FORMAT",
    "REWARDS",
    "SELECTION_FORMAT",
    "ClusteringResult",
    "DeployedPolicy",
    "RankedPolicy",
    "Scorer",
    "Selection",
    "SelectionConfig",
    "ZoneSelection",
    "cluster_policies",
    "elbow_k",
    "export_selection",
    "feature_states",
    "inertia_curve",
    "initial_state",
    "nearest_to_own_centroid",
    "pick_representatives",
    "policy_features",
    "policy_to_onnx",
    "pooled_feature_states",
    "rank_all",
    "select",
    "select_zone",
    "zone_rng",
]
