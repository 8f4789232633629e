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
``x`` in an unbounded space and the action is ``ACTION_LOW + (ACTION_HIGH - ACTION_LOW) * sigmoid(x)``; every density
of an action includes the Jacobian of that squashing (:func:`log_abs_det_jacobian`).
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

__all__ = [
    "ACTION_EPS",
    "ACTION_HIGH",
    "ACTION_LOW",
    "ACTION_SPAN",
    "STATE_DIM",
    "STATE_NAMES",
    "STATE_UNITS",
    "log_abs_det_jacobian",
    "squash",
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
