"""The objective: one definition of "better" from training rewards and OPE to the validation verdict.

An :class:`Objective` weighs the HVAC energy of each carrier group (:data:`bsel.energy.CARRIER_GROUPS`) and adds
a comfort weight per K*h of thermal discomfort. Its *energy* (kWh-equivalent: kWh, primary kWh, currency or
kg CO2e, by the weights' unit) is what the validation verdict compares; its *value* (minus energy minus comfort
weight times discomfort) is what rewards, OPE scores and ground truth maximise.

Presets (:data:`OBJECTIVES`):

- ``site`` (default): every carrier 1 kWh per kWh; the building's HVAC energy at the meter.
- ``source``: site-to-source factors (electricity 2.80, natural gas 1.05, district heating 1.20, district cooling
  0.93 primary kWh per kWh, other fuels 1.01); override them with ``weights``.
- ``cost``, ``carbon``: prices (per kWh) or emission factors (kg CO2e per kWh) per carrier; they have no
  universal values, so they need the user's ``weights`` (every carrier the building uses).
- ``heating`` (thesis reward 3.1, alias ``3.1``): minus the zone's VAV reheat energy only, for reproducing the
  thesis; ``heating+cooling`` (3.2): plus the cooling energy of the zone's air loop. They are not whole-building
  objectives: their building value is the sum of the zone terms.

Per zone and step, the building's objective is split into zone rewards that add up to it: the zone's share of
every carrier group's HVAC energy (:mod:`bsel.sim.attribution`: its own reheat plus a share of the shared air-loop
and plant energy in proportion to its supply air) weighted by the carrier weights, plus the comfort weight times
the zone's own discomfort in the step.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bsel.energy import CARRIER_GROUPS, GROUP_KPI, group_column
from bsel.errors import InputError

__all__ = [
    "DEFAULT_COMFORT_WEIGHT",
    "DEFAULT_OBJECTIVE",
    "OBJECTIVES",
    "THESIS_OBJECTIVES",
    "Objective",
    "ObjectiveError",
    "get_objective",
]

#: kWh-equivalent per K*h of zone discomfort in the presets. Chosen so that comfort is not traded away cheaply:
#: cutting every zone's minimum to the lowest fraction saves site energy but adds discomfort, and at this weight
#: that trade is a loss on the bundled school (docs/OBJECTIVE.md gives the January figures and how to rerun them).
DEFAULT_COMFORT_WEIGHT = 20.0
DEFAULT_OBJECTIVE = "site"
#: Site-to-source factors of the ``source`` preset (primary kWh per delivered kWh; US EPA Portfolio Manager).
SOURCE_FACTORS: dict[str, float] = {
    "electricity": 2.80,
    "natural_gas": 1.05,
    "district_heating": 1.20,
    "district_cooling": 0.93,
    "other_fuels": 1.01,
}
#: The thesis's zone rewards: name -> the per-step log columns they subtract.
THESIS_OBJECTIVES: dict[str, tuple[str, ...]] = {
    "heating": ("reheat_kwh",),
    "heating+cooling": ("reheat_kwh", "cooling_kwh"),
}
_ALIASES = {"3.1": "heating", "3.2": "heating+cooling", "heating_cooling": "heating+cooling"}
#: Every preset name, whole-building objectives first.
OBJECTIVES: tuple[str, ...] = ("site", "source", "cost", "carbon", *THESIS_OBJECTIVES)
#: Display labels of the presets.
OBJECTIVE_LABELS: dict[str, str] = {
    "site": "Site energy (every carrier 1 kWh/kWh) + comfort",
    "source": "Source (primary) energy + comfort",
    "cost": "Energy cost + comfort",
    "carbon": "Emissions + comfort",
    "heating": "Reheat energy only (thesis reward 3.1)",
    "heating+cooling": "Reheat + air-loop cooling energy (thesis reward 3.2)",
}


class ObjectiveError(InputError):
    """An objective that cannot be built or evaluated; the message names the field or column."""


@dataclass(frozen=True)
class Objective:
    """What bsel minimises.

    Attributes
    ----------
    name : preset name (:data:`OBJECTIVES`).
    weights : carrier group -> weight per kWh (every group of :data:`bsel.energy.CARRIER_GROUPS`; empty for the
        thesis objectives).
    comfort_weight : kWh-equivalent per K*h of zone discomfort (0 for the thesis objectives).
    unit : the unit of the weighted energy (``kWh``, ``primary kWh``, the user's currency, ``kg CO2e``).
    """

    name: str
    weights: Mapping[str, float] = field(default_factory=dict)
    comfort_weight: float = 0.0
    unit: str = "kWh"

    @functools.cached_property
    def _weight_vector(self) -> np.ndarray:
        """The carrier weights ``[G]`` in :data:`bsel.energy.CARRIER_GROUPS` order (computed once: training reads
        it every step)."""
        return np.array([self.weights[g] for g in CARRIER_GROUPS], dtype=float)

    @property
    def is_thesis(self) -> bool:
        """Whether this is one of the thesis's zone rewards (reheat / cooling only)."""
        return self.name in THESIS_OBJECTIVES

    @property
    def label(self) -> str:
        return OBJECTIVE_LABELS.get(self.name, self.name)

    def describe(self) -> str:
        """One line for users: the name, weights and comfort weight."""
        if self.is_thesis:
            return self.label
        w = ", ".join(f"{CARRIER_GROUPS[g].split(' (')[0].lower()} {v:g}" for g, v in self.weights.items())
        return f"{self.label}: {w} {self.unit}/kWh; comfort {self.comfort_weight:g} {self.unit} per K*h"

    # -- runs -------------------------------------------------------------------------------------------------
    def energy(self, kpis: Mapping[str, float]) -> float:
        """Weighted HVAC energy of a run from its KPIs (thesis objectives: reheat [+ cooling], kWh)."""
        needed = list(THESIS_OBJECTIVES[self.name]) if self.is_thesis else [GROUP_KPI[g] for g in self.weights]
        missing = [k for k in needed if k not in kpis]
        if missing:
            raise ObjectiveError(f"objective {self.name!r} needs the run's {', '.join(missing)}, which it lacks")
        if self.is_thesis:
            return float(sum(float(kpis[c]) for c in THESIS_OBJECTIVES[self.name]))
        return float(sum(w * float(kpis[GROUP_KPI[g]]) for g, w in self.weights.items()))

    def value(self, kpis: Mapping[str, float]) -> float:
        """Objective value of a run (higher is better): minus energy minus comfort weight times the summed zone
        discomfort (``discomfort_total_kh``)."""
        if not self.comfort_weight:
            return -self.energy(kpis)
        if "discomfort_total_kh" not in kpis:
            raise ObjectiveError(
                f"objective {self.name!r} prices discomfort, but the run's KPIs have no discomfort_total_kh"
            )
        return -(self.energy(kpis) + self.comfort_weight * float(kpis["discomfort_total_kh"]))

    # -- per step and zone ------------------------------------------------------------------------------------
    def required_columns(self) -> tuple[str, ...]:
        """The per-step log columns the zone rewards need."""
        if self.is_thesis:
            return THESIS_OBJECTIVES[self.name]
        cols = tuple(group_column(g) for g, w in self.weights.items() if w != 0)
        return cols + (("discomfort_kh",) if self.comfort_weight else ())

    def zone_rewards(self, columns: Mapping[str, Any]) -> np.ndarray:
        """Per-step zone rewards ``[N]`` (minus weighted kWh per step) from per-step arrays.

        ``columns`` maps log column names to ``[N]`` arrays (a ``ZoneArrays``-like mapping or a DataFrame):
        the zone's energy share per carrier group (``zone_<group>_kwh``) and, with a comfort weight,
        ``discomfort_kh`` (the zone's discomfort in the step, K*h). A missing column is an
        :class:`ObjectiveError` naming it.
        """
        missing = [c for c in self.required_columns() if c not in columns]
        if missing:
            raise ObjectiveError(
                f"objective {self.name!r} needs the column(s) {', '.join(missing)}, which the logs lack"
                + (
                    " (each zone's share of the building's HVAC energy: logs imported without a meter of that "
                    "carrier or without every box's air flow, or written before bsel recorded the shares; "
                    "bsel select then picks such zones by the model alone and says so)"
                    if any(c.startswith("zone_") for c in missing)
                    else ""
                )
            )
        first = np.asarray(columns[self.required_columns()[0]], dtype=np.float64)
        out = np.zeros(first.shape, dtype=np.float64)
        if self.is_thesis:
            for c in THESIS_OBJECTIVES[self.name]:
                out -= np.asarray(columns[c], dtype=np.float64)
        else:
            for g, w in self.weights.items():
                if w:
                    out -= w * np.asarray(columns[group_column(g)], dtype=np.float64)
            if self.comfort_weight:
                out -= self.comfort_weight * np.asarray(columns["discomfort_kh"], dtype=np.float64)
        if not np.all(np.isfinite(out)):
            raise ObjectiveError(f"objective {self.name!r}: the logs hold non-finite energies or discomfort")
        return out

    def step_rewards(
        self,
        *,
        zone_energy: np.ndarray,
        discomfort_kh: np.ndarray,
        reheat_kwh: np.ndarray,
        cooling_kwh: np.ndarray,
    ) -> np.ndarray:
        """Zone rewards ``[Z]`` of one simulated step (what training sees; the runner's
        :class:`~bsel.sim.StepInfo` carries these arrays for the previous step).

        ``zone_energy`` is ``[Z, G]`` (kWh per carrier group, :data:`bsel.energy.CARRIER_GROUPS` order),
        ``discomfort_kh``, ``reheat_kwh`` and ``cooling_kwh`` are ``[Z]``.
        """
        if self.is_thesis:
            out = -np.asarray(reheat_kwh, dtype=float)
            return out - np.asarray(cooling_kwh, dtype=float) if self.name == "heating+cooling" else out
        w = self._weight_vector
        return -(
            np.asarray(zone_energy, dtype=float) @ w + self.comfort_weight * np.asarray(discomfort_kh, dtype=float)
        )

    def step_rewards_from_info(self, info) -> np.ndarray:
        """:meth:`step_rewards` of a runner :class:`~bsel.sim.StepInfo` (the previous step)."""
        return self.step_rewards(
            zone_energy=info.zone_energy,
            discomfort_kh=info.discomfort_kh,
            reheat_kwh=info.reheat_kwh,
            cooling_kwh=info.cooling_kwh,
        )

    # -- edges ------------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "weights": dict(self.weights),
            "comfort_weight": self.comfort_weight,
            "unit": self.unit,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Objective:
        """Rebuild from :meth:`to_dict` (or a bare ``{"name": ...}``), validating every field."""
        if "name" not in data:
            raise ObjectiveError("objective: missing field 'name'")
        return get_objective(
            str(data["name"]),
            weights=data.get("weights") or None,
            comfort_weight=data.get("comfort_weight"),
            unit=data.get("unit"),
        )


def canonical_objective_name(name: str) -> str:
    """The preset name of ``name`` (aliases ``3.1`` / ``3.2`` accepted); :class:`ObjectiveError` otherwise."""
    key = str(name).strip().lower()
    key = _ALIASES.get(key, key)
    if key not in OBJECTIVES:
        raise ObjectiveError(f"unknown objective {name!r}; choose one of {', '.join(OBJECTIVES)} (or 3.1 / 3.2)")
    return key


def get_objective(
    name: str | Objective = DEFAULT_OBJECTIVE,
    *,
    weights: Mapping[str, float] | None = None,
    comfort_weight: float | None = None,
    unit: str | None = None,
) -> Objective:
    """A preset objective, with the user's carrier weights and comfort weight where given.

    ``weights`` may name some carrier groups (the rest keep the preset's value); ``cost`` and ``carbon`` need a
    weight for every carrier group (use 0 for a carrier the building does not use).
    """
    if isinstance(name, Objective):
        return name
    key = canonical_objective_name(name)
    if key in THESIS_OBJECTIVES:
        if weights or comfort_weight:
            raise ObjectiveError(f"objective {key!r} is a thesis reward: it takes no carrier or comfort weights")
        return Objective(key, {}, 0.0, "kWh")
    base = {"site": dict.fromkeys(CARRIER_GROUPS, 1.0), "source": dict(SOURCE_FACTORS)}.get(key, {})
    given = {}
    for g, w in (weights or {}).items():
        if g not in CARRIER_GROUPS:
            raise ObjectiveError(f"objective weights: unknown carrier {g!r}; expected {', '.join(CARRIER_GROUPS)}")
        try:
            w = float(w)
        except (TypeError, ValueError):
            raise ObjectiveError(f"objective weights: {g} must be a number, got {w!r}") from None
        if not np.isfinite(w) or w < 0:
            raise ObjectiveError(f"objective weights: {g} must be a finite number >= 0, got {w}")
        given[g] = w
    merged = {**base, **given}
    missing = [g for g in CARRIER_GROUPS if g not in merged]
    if missing:
        raise ObjectiveError(
            f"objective {key!r} needs a weight for every carrier ({', '.join(missing)} missing; "
            "use 0 for a carrier the building does not use)"
        )
    cw = DEFAULT_COMFORT_WEIGHT if comfort_weight is None else float(comfort_weight)
    if not np.isfinite(cw) or cw < 0:
        raise ObjectiveError(f"comfort weight must be a finite number >= 0, got {comfort_weight!r}")
    default_unit = {"site": "kWh", "source": "primary kWh", "cost": "currency", "carbon": "kg CO2e"}[key]
    return Objective(key, {g: merged[g] for g in CARRIER_GROUPS}, cw, unit or default_unit)
