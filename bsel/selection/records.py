"""The selection record: :class:`Selection` (a policy per zone with what is needed to reproduce and judge it,
``bsel-selection/1`` JSON), its zones (:class:`ZoneSelection`) and their ranked lists (:class:`RankedPolicy`),
and the checks that a selection belongs to a building and a library. Made by :func:`bsel.selection.select`."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bsel.selection.assignment import Assignment
from bsel.selection.clustering import ClusteringResult
from bsel.selection.config import SelectionConfig

__all__ = [
    "MAX_INFO_LIST",
    "SELECTION_FORMAT",
    "RankedPolicy",
    "Selection",
    "ZoneSelection",
    "check_selection_building",
    "check_selection_library",
    "as_float",
    "json_float",
    "jsonable",
]

#: ``format`` of a selection file.
SELECTION_FORMAT = "bsel-selection/1"
#: Arrays in an estimator's ``info`` longer than this are summarised by their shape in the JSON.
MAX_INFO_LIST = 64


def as_float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def json_float(v) -> float | None:
    f = as_float(v)
    return f if math.isfinite(f) else None


def jsonable(v: Any, limit: int | None = None) -> Any:
    """A JSON-safe copy: numpy to Python, NaN/inf to ``None``; arrays and lists longer than ``limit`` (if given)
    summarised by their shape or length."""
    if isinstance(v, Mapping):
        return {str(k): jsonable(x, limit) for k, x in v.items()}
    if isinstance(v, np.ndarray):
        if limit is not None and v.size > limit:
            return {"shape": list(v.shape), "dtype": str(v.dtype)}
        return [jsonable(x, limit) for x in v.tolist()]
    if isinstance(v, list | tuple):
        if limit is not None and len(v) > limit:
            return {"length": len(v)}
        return [jsonable(x, limit) for x in v]
    if isinstance(v, bool | np.bool_):
        return bool(v)
    if isinstance(v, int | np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        return json_float(v)
    if v is None or isinstance(v, str):
        return v
    if isinstance(v, pd.DataFrame | pd.Series):
        return {"shape": list(v.shape)}
    return str(v)


@dataclass(frozen=True)
class RankedPolicy:
    """One entry of a zone's top-k list (scores of the step-5 method on the zone's logs, or minus the mean distance
    from the anchor for an anchored selection; higher is better).

    ``ess`` is the estimator's effective sample size, ``coverage`` the share of logged actions the policy's
    kernel covers, ``ci_low``/``ci_high`` a bootstrap confidence interval of the score (NaN where the
    estimator does not report them).
    """

    policy_id: str
    policy_index: int
    score: float
    rank: int
    ess: float = math.nan
    coverage: float = math.nan
    ci_low: float = math.nan
    ci_high: float = math.nan
    rows_used: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON form (NaN as ``null``; ``rows_used`` an integer when known)."""
        rows = json_float(self.rows_used)
        return {
            "policy_id": self.policy_id,
            "policy_index": int(self.policy_index),
            "score": json_float(self.score),
            "rank": int(self.rank),
            "ess": json_float(self.ess),
            "coverage": json_float(self.coverage),
            "ci_low": json_float(self.ci_low),
            "ci_high": json_float(self.ci_high),
            "rows_used": None if rows is None else int(rows),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RankedPolicy:
        """Inverse of :meth:`to_dict`."""
        return cls(
            policy_id=str(d["policy_id"]),
            policy_index=int(d["policy_index"]),
            score=as_float(d.get("score")),
            rank=int(d["rank"]),
            ess=as_float(d.get("ess")),
            coverage=as_float(d.get("coverage")),
            ci_low=as_float(d.get("ci_low")),
            ci_high=as_float(d.get("ci_high")),
            rows_used=as_float(d.get("rows_used")),
        )


@dataclass(eq=False)
class ZoneSelection:
    """The selection for one target zone.

    Attributes
    ----------
    zone : the target zone.
    policy_id, policy_index : the selected policy (library id and manifest row).
    cluster : the top cluster (0-based; clusters are numbered by their lowest member index).
    n_clusters : k.
    cluster_sizes : members per cluster, ``[k]``.
    representatives : library ids of every cluster's representatives, cluster by cluster (nearest-to-centroid
        member first in each); ``representative_indices`` / ``representative_clusters`` /
        ``representative_scores`` are parallel to it (scores with the step-3 method).
    cluster_scores : mean score of each cluster's representatives with the step-3 method, ``[k]`` (NaN for a cluster
        whose scores are all NaN).
    top_k : the top cluster's members ranked with the step-5 method (with an anchor: every policy, nearest the anchor
        first), best first, at most ``config.top_k``.
    diagnostics : rows used and excluded, methods, ESS/coverage of the selection, warnings, estimator info.
    clustering_summary : the inertia curve, k, how k was chosen, the labels of all policies.
    feature_states : the m states ``[m, 6]`` of the features (last: the zone's initial logged state).
    clustering, step3, step5 : in-memory only (not written to JSON): the full :class:`ClusteringResult`
        (features, centroids, 2-D projection) and the raw estimator results of steps 3 and 5.
    """

    zone: str
    policy_id: str
    policy_index: int
    cluster: int
    n_clusters: int
    cluster_sizes: list[int]
    representatives: list[str]
    representative_indices: list[int]
    representative_clusters: list[int]
    representative_scores: list[float]
    cluster_scores: list[float]
    top_k: list[RankedPolicy]
    diagnostics: dict[str, Any]
    clustering_summary: dict[str, Any] = field(default_factory=dict)
    feature_states: list[list[float]] = field(default_factory=list)
    clustering: ClusteringResult | None = field(default=None, repr=False)
    step3: Any = field(default=None, repr=False)
    step5: Any = field(default=None, repr=False)

    @property
    def score(self) -> float:
        """Method-B score of the selected policy (minus its mean distance from the anchor when anchored)."""
        return self.top_k[0].score if self.top_k else math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON form (the value under ``zones[<zone>]`` of a selection file)."""
        return {
            "policy_id": self.policy_id,
            "policy_index": int(self.policy_index),
            "cluster": int(self.cluster),
            "n_clusters": int(self.n_clusters),
            "cluster_sizes": [int(v) for v in self.cluster_sizes],
            "representatives": list(self.representatives),
            "cluster_scores": [json_float(v) for v in self.cluster_scores],
            "top_k": [r.to_dict() for r in self.top_k],
            "diagnostics": jsonable(self.diagnostics),
            "representative_indices": [int(v) for v in self.representative_indices],
            "representative_clusters": [int(v) for v in self.representative_clusters],
            "representative_scores": [json_float(v) for v in self.representative_scores],
            "clustering": jsonable(self.clustering_summary) if self.clustering_summary else {},
            "feature_states": [[float(v) for v in row] for row in self.feature_states],
        }

    @classmethod
    def from_dict(cls, zone: str, d: Mapping[str, Any]) -> ZoneSelection:
        """Inverse of :meth:`to_dict` (without the in-memory results)."""
        return cls(
            zone=zone,
            policy_id=str(d["policy_id"]),
            policy_index=int(d["policy_index"]),
            cluster=int(d["cluster"]),
            n_clusters=int(d["n_clusters"]),
            cluster_sizes=[int(v) for v in d.get("cluster_sizes", [])],
            representatives=[str(v) for v in d.get("representatives", [])],
            representative_indices=[int(v) for v in d.get("representative_indices", [])],
            representative_clusters=[int(v) for v in d.get("representative_clusters", [])],
            representative_scores=[as_float(v) for v in d.get("representative_scores", [])],
            cluster_scores=[as_float(v) for v in d.get("cluster_scores", [])],
            top_k=[RankedPolicy.from_dict(r) for r in d.get("top_k", [])],
            diagnostics=dict(d.get("diagnostics", {})),
            clustering_summary=dict(d.get("clustering", {})),
            feature_states=[[float(v) for v in row] for row in d.get("feature_states", [])],
        )


def check_selection_building(fingerprint: Mapping[str, Any] | None, building: str, zones, spec) -> None:
    """``ValueError`` unless ``spec`` is the building a selection was made for: the same model and weather
    content and rotation when its ``fingerprint`` recorded them (else the same ``building`` key), and zones that
    are VAV zones of the model."""
    mine = dict(fingerprint or {})
    theirs = spec.fingerprint
    for key, what in (("model_digest", "model"), ("weather_digest", "weather file"), ("north_axis_deg", "rotation")):
        if key in mine and mine[key] != theirs[key]:
            raise ValueError(
                f"this selection was made for another {what} than {theirs['key']}'s "
                f"({mine.get('model', '?')} / {mine.get('weather', '?')}, {key} {mine[key]} vs {theirs[key]}): "
                "select again for this building"
            )
    if not mine and building and spec.key != "custom" and building != spec.key:
        raise ValueError(f"this selection was made for building {building!r}, not {spec.key!r}")
    known = set(spec.load().zone_names)
    unknown = sorted(z for z in zones if z not in known)
    if unknown:
        raise ValueError(f"zones {', '.join(unknown)} of the selection are not VAV zones of {spec.model_path.name}")


def check_selection_library(record: Mapping[str, Any] | None, library) -> None:
    """``ValueError`` unless ``library`` holds the weights a selection's ``library`` record names (by digest;
    records without a digest, from before digests were kept, pass)."""
    recorded = (record or {}).get("digest")
    if recorded and recorded != library.digest:
        raise ValueError(
            f"this selection was made from library {recorded}, not {library.digest} (its policies were "
            "retrained or replaced): select again with this library"
        )


@dataclass(eq=False)
class Selection:
    """A per-zone policy assignment for one building, with what is needed to reproduce and judge it.

    ``building``, ``created_utc`` and ``code_version`` are given by the caller (the CLI); ``logs`` holds
    ``source, start, end, rows`` of the logs used, ``library`` ``name, n_policies, digest`` of the library;
    ``fingerprint`` identifies the building (:attr:`bsel.buildings.BuildingSpec.fingerprint`: model and weather
    digests, rotation; empty when the caller did not give one). :meth:`check_building` and
    :meth:`check_library` refuse a building or library the selection was not made for. ``model_only_zones``:
    zone -> why its credit under the objective cannot be computed from the logs (no meter of a carrier, no air flow
    to split the meters, no setpoints, or not in the logs; :func:`bsel.logs.credit_basis.zones_without_meter_credit`):
    its pick, if it has one, is not scored on the building's meters and rests on the model alone.
    """

    building: str
    created_utc: str
    code_version: str
    logs: dict[str, Any]
    library: dict[str, Any]
    config: SelectionConfig
    zones: dict[str, ZoneSelection]
    fingerprint: dict[str, Any] = field(default_factory=dict)
    model_only_zones: dict[str, str] = field(default_factory=dict)

    # -- consistency -------------------------------------------------------------------------------------------
    def check_building(self, spec) -> None:
        """``ValueError`` unless ``spec`` (a :class:`bsel.buildings.BuildingSpec`) is the building this selection
        was made for (:func:`check_selection_building`)."""
        check_selection_building(self.fingerprint, self.building, self.zones, spec)

    def check_library(self, library) -> None:
        """``ValueError`` unless ``library`` holds the weights this selection was made from (by digest)."""
        check_selection_library(self.library, library)

    # -- views -------------------------------------------------------------------------------------------------
    def assignment(self) -> dict[str, str]:
        """Zone -> selected policy id."""
        return {z: s.policy_id for z, s in self.zones.items()}

    def to_assignment(self) -> Assignment:
        """The per-zone assignment this selection deploys, without its evidence."""
        return Assignment(self.assignment())

    def table(self) -> pd.DataFrame:
        """One row per zone: selection, its score, cluster, k, rows used, ESS and coverage."""
        rows = []
        for z, s in self.zones.items():
            best = s.top_k[0] if s.top_k else None
            rows.append(
                {
                    "zone": z,
                    "policy_id": s.policy_id,
                    "policy_index": s.policy_index,
                    "score": s.score,
                    "cluster": s.cluster,
                    "n_clusters": s.n_clusters,
                    "cluster_size": s.cluster_sizes[s.cluster] if s.cluster_sizes else 0,
                    "rows_used": s.diagnostics.get("rows_used"),
                    "ess": best.ess if best else math.nan,
                    "coverage": best.coverage if best else math.nan,
                }
            )
        return pd.DataFrame(rows)

    # -- JSON --------------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The ``bsel-selection/1`` JSON object."""
        return {
            "format": SELECTION_FORMAT,
            "building": self.building,
            "created_utc": self.created_utc,
            "code_version": self.code_version,
            "logs": jsonable(self.logs),
            "library": jsonable(self.library),
            "options": self.config.to_dict(),
            "building_fingerprint": jsonable(self.fingerprint),
            "zones": {z: s.to_dict() for z, s in self.zones.items()},
            # only when some zone has no meter-based credit (files of selections without it stay as they were)
            **({"model_only_zones": dict(self.model_only_zones)} if self.model_only_zones else {}),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Selection:
        """Inverse of :meth:`to_dict`; refuses other formats."""
        if d.get("format") != SELECTION_FORMAT:
            raise ValueError(f"not a {SELECTION_FORMAT} file (format {d.get('format')!r})")
        return cls(
            building=str(d.get("building", "")),
            created_utc=str(d.get("created_utc", "")),
            code_version=str(d.get("code_version", "")),
            logs=dict(d.get("logs", {})),
            library=dict(d.get("library", {})),
            config=SelectionConfig.from_dict(d.get("options", {})),
            zones={str(z): ZoneSelection.from_dict(str(z), v) for z, v in d.get("zones", {}).items()},
            fingerprint=dict(d.get("building_fingerprint") or {}),
            model_only_zones={str(z): str(w) for z, w in (d.get("model_only_zones") or {}).items()},
        )

    def to_json(self, path: str | os.PathLike[str] | None = None, *, indent: int | None = 2) -> str:
        """The selection as JSON text (strict JSON: NaN written as ``null``); also written to ``path`` if given."""
        text = json.dumps(self.to_dict(), indent=indent, allow_nan=False) + "\n"
        if path is not None:
            Path(path).write_text(text, encoding="utf-8")
        return text

    @classmethod
    def from_json(cls, source: str | os.PathLike[str]) -> Selection:
        """Read a selection from JSON text or from a file path."""
        if isinstance(source, str) and source.lstrip().startswith("{"):
            text = source
        else:
            text = Path(source).read_text(encoding="utf-8")
        return cls.from_dict(json.loads(text))


# ------------------------------------------------------------------------------------------------------------
# Selection
# ------------------------------------------------------------------------------------------------------------
