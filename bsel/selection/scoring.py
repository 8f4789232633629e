"""What the selection scores and how: a zone's logged rows, the injected OPE scorer, and its result on a subset
of the library as one record.

Every OPE call of the selection (steps 3 and 5, :func:`~bsel.selection.ranking.rank_all`) goes through a
*scorer* with the signature of :func:`bsel.ope.score_policies` (the default), so tests and studies can inject
their own.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from bsel.logs.errors import UnknownZoneError
from bsel.logs.loader import LogTable, ZoneArrays, to_arrays
from bsel.policies.bank import PolicyBank
from bsel.selection.config import SelectionConfig

__all__ = [
    "RANKED_DIAGNOSTICS",
    "NO_MODEL_FLOOR",
    "SCHEDULED_FLOOR",
    "Progress",
    "Scored",
    "Scorer",
    "floor_diagnostic",
    "score_subset",
    "zone_data",
    "zone_list",
]

#: ``scorer(method, bank, data, *, reward, random_state, n_bootstrap, **options) -> OPEResult`` (an object with
#: ``scores`` ``[P]``, higher is better, and ``diagnostics``, a DataFrame with one row per policy in bank order
#: and columns among ``rows_used, ess, coverage, ci_low, ci_high``; ``info``, a dict, is optional).
Scorer = Callable[..., Any]
#: ``progress(done, total, message)``: called before each zone (``done`` zones finished) and once at the end.
Progress = Callable[[int, int, str], None]
#: Per-policy diagnostics carried from the estimators into the ranked lists (a subset of
#: :data:`bsel.ope.DIAGNOSTIC_COLUMNS`).
RANKED_DIAGNOSTICS: tuple[str, ...] = ("rows_used", "ess", "coverage", "ci_low", "ci_high")


#: The ``floor`` diagnostic of a zone whose ventilation floor is scheduled (its OPE scores the policies unclipped).
SCHEDULED_FLOOR = "scheduled: not clipped in OPE"
#: The ``floor`` diagnostic of a zone the building's model lacks.
NO_MODEL_FLOOR = "not in the model: not clipped in OPE"


def floor_diagnostic(floors: Mapping[str, float | None] | None, zone: str) -> tuple[float | None, dict[str, Any]]:
    """``(action_floor, diagnostics)`` of ``zone`` from the building model's floors (zone -> constant minimum
    fraction, or None for a scheduled one; :func:`bsel.validation.refine.model_floors`): the floor the OPE clips
    at (None: not clipped) and the ``floor`` entry of the zone's diagnostics (nothing without ``floors``)."""
    if floors is None:
        return None, {}
    if zone not in floors:
        return None, {"floor": NO_MODEL_FLOOR}
    f = floors[zone]
    return (None, {"floor": SCHEDULED_FLOOR}) if f is None else (float(f), {"floor": float(f)})


def zone_list(logs: LogTable, zones: str | Iterable[str] | None) -> list[str]:
    """The zones to select for, in the given order without repeats; ``None``: every zone of the logs.

    Raises
    ------
    UnknownZoneError
        If a zone has no rows in the logs.
    """
    known = logs.zones
    if zones is None:
        return known
    wanted = [zones] if isinstance(zones, str) else [str(z) for z in zones]
    for z in wanted:
        if z not in known:
            raise UnknownZoneError(z, known)
    return list(dict.fromkeys(wanted))


def zone_data(logs: LogTable, zone: str, include_hvac_off: bool) -> ZoneArrays:
    """The logged steps of ``zone`` to score (the air loop's off steps left out unless ``include_hvac_off``).

    Raises
    ------
    ValueError
        If no step is left to score.
    """
    data = to_arrays(logs, zone, include_hvac_off=include_hvac_off)
    if len(data) == 0:
        hint = "" if include_hvac_off else " (all its steps have the air loop off; include_hvac_off scores them)"
        raise ValueError(f"zone {zone!r} has no logged steps to score{hint}")
    return data


@dataclass(frozen=True, eq=False)
class Scored:
    """Scores of a subset of the library: ``indices [n]`` into the library, ``scores [n]`` (higher is better),
    ``diagnostics`` (``n`` rows, columns :data:`RANKED_DIAGNOSTICS`, NaN where the estimator gave none), the
    estimator's ``info`` and its raw ``result``."""

    indices: np.ndarray
    scores: np.ndarray
    diagnostics: pd.DataFrame
    info: dict
    result: Any

    @classmethod
    def from_result(cls, result: Any, indices: np.ndarray, method: str) -> Scored:
        """The scores and diagnostics of an estimator's ``result`` on the policies ``indices`` of the library.

        Raises
        ------
        ValueError
            If the result holds another number of scores than ``indices``.
        """
        scores = np.asarray(result.scores, dtype=np.float64).reshape(-1)
        if scores.size != indices.size:
            raise ValueError(f"scorer returned {scores.size} scores for {indices.size} policies ({method})")
        raw = getattr(result, "diagnostics", None)
        diag = pd.DataFrame(index=range(indices.size))
        for col in RANKED_DIAGNOSTICS:
            if isinstance(raw, pd.DataFrame) and col in raw.columns and len(raw) == indices.size:
                diag[col] = pd.to_numeric(raw[col], errors="coerce").to_numpy(dtype=np.float64)
            else:
                diag[col] = np.nan
        info = getattr(result, "info", None)
        return cls(indices, scores, diag, dict(info) if isinstance(info, Mapping) else {}, result)


def score_subset(
    scorer: Scorer,
    method: str,
    bank: PolicyBank,
    indices: np.ndarray,
    data: ZoneArrays,
    config: SelectionConfig,
    options: Mapping[str, Any],
    action_floor: float | None = None,
) -> Scored:
    """The policies ``indices [n]`` of ``bank`` scored with ``method`` on one zone's ``data`` (reward, seed and
    bootstrap from ``config``, estimator ``options`` as given). With ``action_floor`` (the zone's ventilation
    floor) the scorer evaluates the clipped policies ``max(action, floor)`` (``action_floor`` of
    :func:`bsel.ope.score_policies`); ``None`` passes nothing, so a scorer without that option still works."""
    indices = np.asarray(indices, dtype=np.int64)
    sub = bank if indices.size == len(bank) and np.array_equal(indices, np.arange(len(bank))) else bank.subset(indices)
    result = scorer(
        method,
        sub,
        data,
        reward=config.reward,
        random_state=config.seed,
        n_bootstrap=config.n_bootstrap,
        **({} if action_floor is None else {"action_floor": float(action_floor)}),
        **dict(options),
    )
    return Scored.from_result(result, indices, method)
