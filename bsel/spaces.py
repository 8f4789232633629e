"""The control problem's state and action spaces (METHOD.md section 1), shared by every layer.

State of one VAV zone, in this order (shape ``(6,)``):

===  =======================  ======  ==============================================
idx  name                     unit    EnergyPlus source
===  =======================  ======  ==============================================
0    outdoor_temp_c           degC    Site Outdoor Air Drybulb Temperature
1    direct_solar_w_m2        W/m2    Site Direct Solar Radiation Rate per Area
2    hour                     h       hour of day, 0-23
3    zone_rh_pct              %       Zone Air Relative Humidity
4    zone_temp_c              degC    Zone Mean Air Temperature
5    occupied                 0/1     Zone People Occupant Count > 0
===  =======================  ======  ==============================================

Action: the zone VAV box minimum air-flow fraction in ``[ACTION_LOW, ACTION_HIGH]``. Policies output a Gaussian
``x`` in an unbounded pre-action space, mapped to the action by one of two action maps (:data:`ACTION_MAPS`), a
property of each policy:

- ``sigmoid`` (the thesis's): ``a = ACTION_LOW + (ACTION_HIGH - ACTION_LOW) * sigmoid(x)``; every density of an
  action includes the Jacobian of that squashing (:func:`log_abs_det_jacobian`). The bounds are reached only in the
  limit.
- ``clip`` (stable-baselines3's set-up for a box action: the Gaussian lives on the box rescaled to [-1, 1] and its
  samples are clipped there): ``a = ACTION_LOW + (ACTION_HIGH - ACTION_LOW) * (clip(x, -1, 1) + 1) / 2``. A policy
  whose mean passes a bound sits exactly on it. Inside the box the map is affine (``log |da/dx| = log(span / 2)``);
  the densities of actions use that constant, and a logged action on a bound is given the density there (the
  same treatment as the ``sigmoid`` map's, which clips the action just inside the bound).

:func:`to_action`, :func:`to_pre_action` and :func:`log_jacobian` take a flag ``clipped`` (a bool, or a bool array
or tensor broadcasting against the values: one flag per policy) and apply the map of each.
"""

from __future__ import annotations

import math

import numpy as np
import torch

#: The simulated year of logs and runs (1 January 2017 is a Sunday, EnergyPlus's default start day; not a leap
#: year), the control step in minutes and the steps per hour: one home for the time base of runs and logs.
SIM_YEAR = 2017  # 1 January 2017 is a Sunday, the EnergyPlus default start day; not a leap year
STEP_MINUTES = 15
STEPS_PER_HOUR = 60 // STEP_MINUTES

STATE_NAMES: tuple[str, ...] = (
    "outdoor_temp_c",
    "direct_solar_w_m2",
    "hour",
    "zone_rh_pct",
    "zone_temp_c",
    "occupied",
)
STATE_UNITS: dict[str, str] = {
    "outdoor_temp_c": "degC",
    "direct_solar_w_m2": "W/m2",
    "hour": "h (0-23)",
    "zone_rh_pct": "%",
    "zone_temp_c": "degC",
    "occupied": "0/1",
}
STATE_DIM = len(STATE_NAMES)
ACTION_LOW = 0.1
ACTION_HIGH = 1.0
ACTION_SPAN = ACTION_HIGH - ACTION_LOW
#: Actions are clipped this far inside the open interval before taking log-odds, so that a logged action of exactly
#: 0.1 or 1.0 never gives an infinite pre-squash value (a defect of the published code, METHOD.md 9).
ACTION_EPS = 1e-6

#: The action maps a policy can have (module docstring); ``clipped`` flags select ``clip``.
ACTION_MAPS: tuple[str, ...] = ("sigmoid", "clip")


def action_map_name(clipped: bool) -> str:
    """The name in :data:`ACTION_MAPS` of a policy's action map from its ``clipped`` flag."""
    return "clip" if clipped else "sigmoid"


__all__ = [
    "ACTION_EPS",
    "ACTION_MAPS",
    "ACTION_HIGH",
    "ACTION_LOW",
    "ACTION_SPAN",
    "LOG_BOX_JACOBIAN",
    "action_map_name",
    "STATE_DIM",
    "STATE_NAMES",
    "STATE_UNITS",
    "box_action",
    "box_pre_action",
    "log_abs_det_jacobian",
    "log_jacobian",
    "squash",
    "to_action",
    "to_pre_action",
    "unsquash",
]


def squash(x):
    """Map an unbounded pre-action ``x`` (array or tensor, any shape) to an action in [0.1, 1]."""
    if isinstance(x, torch.Tensor):
        return ACTION_LOW + ACTION_SPAN * torch.sigmoid(x)
    return ACTION_LOW + ACTION_SPAN / (1.0 + np.exp(-np.asarray(x, dtype=float)))


def unsquash(a):
    """Inverse of :func:`squash`; actions are clipped to ``(0.1 + eps, 1 - eps)`` first (finite log-odds)."""
    if isinstance(a, torch.Tensor):
        u = ((a - ACTION_LOW) / ACTION_SPAN).clamp(ACTION_EPS, 1 - ACTION_EPS)
        return torch.log(u) - torch.log1p(-u)
    u = np.clip((np.asarray(a, dtype=float) - ACTION_LOW) / ACTION_SPAN, ACTION_EPS, 1 - ACTION_EPS)
    return np.log(u) - np.log1p(-u)


def log_abs_det_jacobian(x):
    """``log |da/dx|`` of the squashing at pre-action ``x``: ``log(0.9) + log sigmoid(x) + log sigmoid(-x)``.

    The density of an action is ``p_a(a) = p_x(x) / |da/dx|``, so ``log p_a = log p_x - log_abs_det_jacobian(x)``.
    """
    if isinstance(x, torch.Tensor):
        return math.log(ACTION_SPAN) + torch.nn.functional.logsigmoid(x) + torch.nn.functional.logsigmoid(-x)
    x = np.asarray(x, dtype=float)
    return math.log(ACTION_SPAN) - np.logaddexp(0.0, -x) - np.logaddexp(0.0, x)


#: ``log |da/dx|`` of the ``clip`` map inside the box: the box [0.1, 1] is [-1, 1] rescaled.
LOG_BOX_JACOBIAN = math.log(ACTION_SPAN / 2.0)


def box_action(x):
    """The ``clip`` map: ``ACTION_LOW + span * (clip(x, -1, 1) + 1) / 2`` (array or tensor, any shape)."""
    if isinstance(x, torch.Tensor):
        return ACTION_LOW + ACTION_SPAN * 0.5 * (x.clamp(-1.0, 1.0) + 1.0)
    return ACTION_LOW + ACTION_SPAN * 0.5 * (np.clip(np.asarray(x, dtype=float), -1.0, 1.0) + 1.0)


def box_pre_action(a):
    """Inverse of :func:`box_action` on the box: ``2 (a - low) / span - 1``, actions clipped to [0.1, 1] first."""
    if isinstance(a, torch.Tensor):
        return 2.0 * (a.clamp(ACTION_LOW, ACTION_HIGH) - ACTION_LOW) / ACTION_SPAN - 1.0
    return 2.0 * (np.clip(np.asarray(a, dtype=float), ACTION_LOW, ACTION_HIGH) - ACTION_LOW) / ACTION_SPAN - 1.0


def _where(clipped, if_clipped, if_not):
    """``if_clipped`` where ``clipped``, else ``if_not``; a plain bool picks one without computing a mix."""
    if isinstance(clipped, (bool, np.bool_)):
        return if_clipped() if clipped else if_not()
    if isinstance(clipped, torch.Tensor):
        if not bool(clipped.any()):
            return if_not()
        if bool(clipped.all()):
            return if_clipped()
        return torch.where(clipped, if_clipped(), if_not())
    flags = np.asarray(clipped, dtype=bool)
    if not flags.any():
        return if_not()
    if flags.all():
        return if_clipped()
    return np.where(flags, if_clipped(), if_not())


def to_action(x, clipped=False):
    """Action in [0.1, 1] of pre-actions ``x``, per the action map that ``clipped`` selects (module docstring)."""
    return _where(clipped, lambda: box_action(x), lambda: squash(x))


def to_pre_action(a, clipped=False):
    """Pre-action of actions ``a`` in [0.1, 1] (:func:`unsquash` or :func:`box_pre_action`), per ``clipped``."""
    return _where(clipped, lambda: box_pre_action(a), lambda: unsquash(a))


def log_jacobian(x, clipped=False):
    """``log |da/dx|`` at pre-actions ``x`` per ``clipped`` (:func:`log_abs_det_jacobian`, or the constant of the
    ``clip`` map); the shape of ``x`` broadcast against ``clipped``."""

    def box():
        if isinstance(x, torch.Tensor):
            return torch.full_like(x, LOG_BOX_JACOBIAN)
        return np.full_like(np.asarray(x, dtype=float), LOG_BOX_JACOBIAN)

    return _where(clipped, box, lambda: log_abs_det_jacobian(x))
