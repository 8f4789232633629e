"""Selection as one job: the two-step selection of a policy per zone from the building's logs, or, anchored, the
library policy acting most like a fixed fraction. ``bsel select`` runs :func:`select_policies`, the app's
Selection page :func:`select_from_logs` zone by zone; :func:`best_fixed_anchor` is ``bsel select --anchor best``.

A zone whose credit under the objective the logs cannot give (no meter of a carrier, no air flow to split the
meters, no setpoints: :func:`bsel.logs.credit_basis.zones_without_meter_credit`) is never scored on a missing column
read as zero. Its pick **rests on the model alone**: the library policy acting most like the selection's anchor,
or without one like the zone's own logged minimum fraction (the median of its logged actions, the building's own
behaviour), with no OPE score (steps 3 and 5 are not scored), evidence ``weak`` and the reason in its
diagnostics (``credit``); the refinement and the guard in the building's model (``bsel validate``) are what judge
it. The selection lists such zones in ``model_only_zones``, with the zones of the building the logs lack.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from bsel.logs.credit_basis import zones_without_meter_credit
from bsel.logs.errors import UnknownZoneError
from bsel.logs.loader import to_arrays
from bsel.objective import Objective
from bsel.selection import Selection, SelectionConfig
from bsel.selection import select as two_step_select
from bsel.spaces import ACTION_HIGH, ACTION_LOW

__all__ = [
    "MODEL_ONLY_CREDIT",
    "AnchorChoice",
    "best_fixed_anchor",
    "logged_anchor",
    "select_from_logs",
    "select_policies",
]

#: The diagnostics entry of a zone whose pick rests on the model alone.
MODEL_ONLY_CREDIT = "model alone"


def select_policies(
    spec,
    library,
    logs,
    config: SelectionConfig,
    zones: Sequence[str] | None = None,
) -> Selection:
    """The :class:`~bsel.selection.Selection` of every zone of ``logs`` (or of ``zones``).

    Parameters
    ----------
    spec : the :class:`~bsel.buildings.BuildingSpec` the logs come from (its key and model fingerprint are
        recorded, so validation and export can check the building; its zones that the logs lack are named in
        ``model_only_zones``; the OPE scores the clipped policies ``max(action, floor)`` at each zone's
        constant ventilation floor, :func:`bsel.validation.refine.model_floors`, recorded in the diagnostics'
        ``floor``, which says so where the floor is scheduled and not clipped); ``None`` records no building.
    library : the :class:`~bsel.policies.PolicyLibrary` to choose from.
    logs : the building's :class:`~bsel.logs.LogTable`.
    config : the :class:`~bsel.selection.SelectionConfig` (methods of the two steps, objective, top-k, seed,
        anchor).
    zones : only these zones (default: every zone of the logs).
    """
    floors = None
    if spec is not None:
        from bsel.validation.refine import model_floors

        floors = model_floors(spec)
    return select_from_logs(
        library,
        logs,
        config,
        zones,
        building="" if spec is None else spec.key,
        fingerprint=None if spec is None else spec.fingerprint,
        building_zones=None if spec is None else spec.load().zone_names,
        floors=floors,
    )


def select_from_logs(
    library,
    logs,
    config: SelectionConfig,
    zones: Sequence[str] | None = None,
    *,
    building: str = "",
    fingerprint: Mapping[str, Any] | None = None,
    building_zones: Sequence[str] | None = None,
    floors: Mapping[str, float | None] | None = None,
) -> Selection:
    """:func:`bsel.selection.select` for the zones with a meter-based credit under ``config.reward``, and for the
    others a pick that rests on the model alone (module docstring), all in one :class:`~bsel.selection.Selection`
    whose ``model_only_zones`` says which and why.

    ``building_zones`` (the building's VAV zones): those the logs lack are named in ``model_only_zones`` too when
    ``zones`` is not given. A zone of ``zones`` the logs lack is an :class:`~bsel.logs.UnknownZoneError`.
    ``floors`` (zone -> the model's constant ventilation floor, None where scheduled): the OPE scores the clipped
    policies and every zone's diagnostics record its ``floor`` (:func:`bsel.selection.two_step.select_zone`).
    """
    wanted = list(dict.fromkeys(zones)) if zones else list(logs.zones)
    for zone in wanted:
        if zone not in set(logs.zones):
            raise UnknownZoneError(zone, logs.zones)
    model_only = zones_without_meter_credit(
        logs, config.reward, zones=zones or None, building_zones=None if zones else building_zones
    )
    stamp = dict(building=building, fingerprint=dict(fingerprint or {}), floors=floors)
    metered = [z for z in wanted if z not in model_only]
    selection = two_step_select(library, logs, config, zones=metered, **stamp)
    picked = dict(selection.zones)
    for zone in (z for z in wanted if z in model_only):
        anchor = config.anchor if config.anchor is not None else logged_anchor(logs, zone, config.include_hvac_off)
        part = two_step_select(
            library,
            logs,
            dataclasses.replace(config, anchor=anchor),
            zones=[zone],
            scorer=_not_scored(model_only[zone]),
            created_utc=selection.created_utc,
            code_version=selection.code_version,
            **stamp,
        )
        entry = part.zones[zone]
        like = "the selection's anchor" if config.anchor is not None else "the zone's median logged action"
        entry.diagnostics.update(
            credit=MODEL_ONLY_CREDIT,
            credit_reason=model_only[zone],
            anchor_rule=like,
            evidence="weak",
            evidence_reasons=[
                f"no meter-based credit under {config.reward}: {model_only[zone]}; the pick acts like {anchor:g} "
                f"({like}) and rests on the model alone: check it with bsel validate (refinement and guard)"
            ],
        )
        picked[zone] = entry
    selection.zones = {z: picked[z] for z in wanted}
    selection.model_only_zones = model_only
    return selection


def logged_anchor(logs, zone: str, include_hvac_off: bool = False) -> float:
    """The median of ``zone``'s logged actions (the building's own minimum fraction), within the policies'
    action range: the anchor of a pick that rests on the model alone."""
    actions = to_arrays(logs, zone, include_hvac_off=include_hvac_off).actions
    if not len(actions):
        raise ValueError(f"zone {zone!r} has no logged steps to take its own minimum fraction from")
    return float(np.clip(np.median(actions), ACTION_LOW, ACTION_HIGH))


@dataclass(frozen=True)
class _NotScored:
    """What the scorer of a zone without meter-based credit returns: no score (NaN) for any policy."""

    scores: np.ndarray
    info: dict


def _not_scored(why: str):
    """A scorer (signature of :func:`bsel.ope.score_policies`) that scores nothing: the zone's rewards cannot be
    computed from the logs (``why``), and a missing column is never read as zero."""

    def scorer(method, bank, data, **_options) -> _NotScored:
        return _NotScored(np.full(len(bank), np.nan), {"not_scored": f"{method}: {why}"})

    return scorer


@dataclass(frozen=True)
class AnchorChoice:
    """The best fixed fraction over the logged period, the anchor of ``bsel select --anchor best``.

    Attributes
    ----------
    start, days : the simulated period (the logs' first day, whole days covering them).
    fraction : the best fixed minimum fraction in every zone, ``None`` when none beats the controller.
    energy_change : the fraction's relative change of the objective energy against the controller (``None``
        without a fraction).
    """

    start: str
    days: int
    fraction: float | None
    energy_change: float | None

    @property
    def period(self) -> str:
        """The period in words."""
        return f"{self.days} days from {self.start} (the logged period)"


def best_fixed_anchor(spec, logs, objective: str | Objective, workers: int = 2) -> AnchorChoice:
    """Simulate the same fixed fraction in every zone over the logged period
    (:func:`bsel.validation.baseline.fixed_fraction_baseline`) and return the best as an anchor."""
    from bsel.validation.baseline import fixed_fraction_baseline

    start, days = logs.start.strftime("%m-%d"), max(1, math.ceil(logs.days))
    report = fixed_fraction_baseline(spec, start, days, objective=objective, workers=workers)
    if report.best is None:
        return AnchorChoice(start, days, None, None)
    return AnchorChoice(start, days, float(report.best), report.fixed[report.best]["energy_change"])
