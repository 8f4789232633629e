"""Which zones of a log have a meter-based credit under an objective, and why the others do not.

A zone's reward under a whole-building objective (``site``, ``source``, ``cost``, ``carbon``) is its share of the
building's metered HVAC energy per carrier (``zone_<carrier>_kwh``) plus the comfort weight times its discomfort
(from the setpoint columns): :meth:`bsel.objective.Objective.required_columns`. Logs imported from a building
without a meter of a carrier it uses, without the boxes' air flow to split the meters, or without setpoints lack
those columns, and a zone an import had to leave out (no air flow or discharge temperature to derive its reheat)
is not in the logs at all. The selection cannot score such a zone from the logs (it never reads a missing column
as zero): its pick **rests on the model alone**, i.e. on the refinement and the guard in the building's model
(``bsel validate``). :func:`zones_without_meter_credit` names them with the reason; ``bsel select`` writes them into
the selection (``model_only_zones``) and into each such zone's diagnostics.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from bsel.energy import CARRIER_GROUPS, group_column
from bsel.objective import get_objective

__all__ = ["NOT_LOGGED", "missing_credit_columns", "zones_by_reason", "zones_without_meter_credit"]

#: Why a zone of the building that is not in the logs has no credit from them.
NOT_LOGGED = (
    "not in the logs, so nothing of it is scored and it has no pick: the building's own controller keeps it (an "
    "import leaves out a zone whose reheat it cannot derive and names the points it lacks in its report)"
)
_SETPOINTS = ("heating_setpoint_c", "cooling_setpoint_c")


def _why(column: str) -> str:
    for group in CARRIER_GROUPS:
        if column == group_column(group):
            return (
                f"the logs have no {column} (no {group} meter in the export, not stated absent, or no air flow of "
                "every box to split it over the zones)"
            )
    if column == "discomfort_kh":
        return "the logs have no heating_setpoint_c / cooling_setpoint_c for the objective's comfort term"
    return f"the logs have no {column}"


def zones_by_reason(model_only: Mapping[str, str]) -> dict[str, list[str]]:
    """Reason -> the zones it applies to, in order, of a ``zone -> reason`` mapping (``model_only_zones``)."""
    by_reason: dict[str, list[str]] = {}
    for zone, why in model_only.items():
        by_reason.setdefault(why, []).append(zone)
    return by_reason


def missing_credit_columns(columns: Iterable[str], objective) -> list[str]:
    """The log columns an objective's zone rewards need that ``columns`` (a log's column names) lack;
    ``discomfort_kh`` stands for the setpoint columns it is computed from."""
    have = set(columns)
    if set(_SETPOINTS) <= have:
        have.add("discomfort_kh")
    return [c for c in get_objective(objective).required_columns() if c not in have]


def zones_without_meter_credit(
    logs,
    objective,
    zones: Iterable[str] | None = None,
    building_zones: Iterable[str] | None = None,
) -> dict[str, str]:
    """Zone -> why its credit under ``objective`` (a name or :class:`~bsel.objective.Objective`) cannot be computed
    from ``logs`` (a :class:`~bsel.logs.LogTable`); zones with a meter-based credit are not in it.

    Parameters
    ----------
    zones : the zones asked about (default: every zone of the logs, and with ``building_zones`` every zone of the
        building).
    building_zones : the building's VAV zones: those the logs lack are named too (:data:`NOT_LOGGED`), when
        ``zones`` is not given.

    The thesis objectives (``heating``, ``heating+cooling``) need only the required log columns, so every logged
    zone has their credit.
    """
    logged = list(logs.zones)
    if zones is None:
        wanted = logged + [z for z in (building_zones or ()) if z not in set(logged)]
    else:
        wanted = list(dict.fromkeys(zones))
    missing = missing_credit_columns(logs.frame.columns, objective)
    reason = "; ".join(_why(c) for c in missing)
    out: dict[str, str] = {}
    for zone in wanted:
        if zone not in set(logged):
            out[zone] = NOT_LOGGED
        elif reason:
            out[zone] = reason
    return out
