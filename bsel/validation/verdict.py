"""The verdict: is a candidate an improvement over the building's own controller, by the objective?"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from bsel.objective import DEFAULT_OBJECTIVE, Objective, get_objective

__all__ = ["kpi_change", "ventilation_limit", "verdict"]


def _finite(x: Any) -> float | None:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def kpi_change(default: Mapping[str, float], selected: Mapping[str, float]) -> tuple[dict, dict]:
    """Relative change ``(selected - default) / |default|`` (``None`` when the default is 0) and the difference
    ``selected - default`` of every KPI in both."""
    rel, diff = {}, {}
    for k in default:
        if k not in selected:
            continue
        d, s = _finite(default[k]), _finite(selected[k])
        if d is None or s is None:
            rel[k], diff[k] = None, None
            continue
        diff[k] = s - d
        rel[k] = (s - d) / abs(d) if d != 0 else None
    return rel, diff


def verdict(
    default: Mapping[str, float],
    selected: Mapping[str, float],
    *,
    tolerance: float = 0.05,
    discomfort_abs_tol_kh: float = 0.0,
    objective: str | Objective = DEFAULT_OBJECTIVE,
) -> dict[str, Any]:
    """The rule of docs/METHOD.md 8: an improvement only if the objective's energy falls without raising
    discomfort beyond a tolerance and without leaving zones short of outdoor air for longer than the default
    controller does (:func:`ventilation_limit`).

    Parameters
    ----------
    default, selected : KPI dicts.
    tolerance : allowed relative rise of the mean zone discomfort (``discomfort_kh``), e.g. 0.05 = 5 %.
    discomfort_abs_tol_kh : allowed absolute rise (K*h, mean over zones) on top of the relative one (0 by default:
        the relative tolerance is the whole allowance).
    objective : the objective whose weighted HVAC energy must fall (``site``: every HVAC end use in every
        carrier, plant included; never electricity alone).

    Returns
    -------
    dict
        ``improvement`` (bool), ``energy_saved``, ``comfort_ok``, ``energy_change`` (relative),
        ``discomfort_change`` (relative, ``None`` for a zero default), ``discomfort_limit_kh``, ``reason`` and
        ``summary`` (one line: "improvement: ..." or "no improvement: ...").
    """
    if tolerance < 0 or discomfort_abs_tol_kh < 0:
        raise ValueError("tolerances must be >= 0")
    objective = get_objective(objective)
    energy_key = f"{objective.name} energy ({objective.unit})"
    e_d, e_s = objective.energy(default), objective.energy(selected)
    c_d, c_s = float(default["discomfort_kh"]), float(selected["discomfort_kh"])
    limit = c_d * (1.0 + tolerance) + discomfort_abs_tol_kh
    saved = e_s < e_d
    comfort_ok = c_s <= limit
    if saved and comfort_ok:
        reason = f"saves {100 * (e_d - e_s) / e_d:.1f} % of {energy_key} with discomfort within tolerance"
    elif saved:
        reason = (
            f"saves {100 * (e_d - e_s) / e_d:.1f} % of {energy_key} but raises discomfort from {c_d:.2f} to "
            f"{c_s:.2f} K*h (limit {limit:.2f})"
        )
    else:
        reason = f"uses {100 * (e_s - e_d) / e_d if e_d else float('inf'):.1f} % more {energy_key} than the default"
    vent_limit, vent_ok = ventilation_limit(default, selected)
    if not vent_ok and saved and comfort_ok:
        reason = (
            f"saves {100 * (e_d - e_s) / e_d:.1f} % of {energy_key} but leaves zones short of outdoor air for "
            f"{float(selected['ventilation_short_h']):.2f} occupied zone-hours, more than the default's "
            f"{vent_limit:.2f}"
        )
    improvement = bool(saved and comfort_ok and vent_ok)
    return {
        "improvement": improvement,
        "ventilation_ok": bool(vent_ok),
        "ventilation_short_h_limit": vent_limit,
        "energy_saved": bool(saved),
        "comfort_ok": bool(comfort_ok),
        "objective": objective.name,
        "energy_default": e_d,
        "energy_selected": e_s,
        "energy_change": (e_s - e_d) / abs(e_d) if e_d else None,
        "discomfort_change": (c_s - c_d) / abs(c_d) if c_d else None,
        "discomfort_limit_kh": limit,
        "tolerance": tolerance,
        "discomfort_abs_tol_kh": discomfort_abs_tol_kh,
        "reason": reason,
        "summary": ("improvement: " if improvement else "no improvement: ") + reason,
    }


def ventilation_limit(default: Mapping[str, float], selected: Mapping[str, float]) -> tuple[float | None, bool]:
    """``(limit, ok)``: a candidate may leave zones short of outdoor air for at most as many occupied zone-hours
    as the default controller does (``ventilation_short_h``, :mod:`bsel.sim.ventilation`); ``(None, True)`` when
    either run has no ventilation figure (the model states no requirement)."""
    d, s = _finite(default.get("ventilation_short_h")), _finite(selected.get("ventilation_short_h"))
    if d is None or s is None:
        return None, True
    return d, s <= d + 1e-9
