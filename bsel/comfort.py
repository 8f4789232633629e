"""Thermal discomfort, the one definition used by KPIs, logs and objectives."""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["zone_discomfort"]


def zone_discomfort(records: pd.DataFrame, step_hours: float) -> pd.Series:
    """Per-step discomfort (K*h) of each record: while occupied, the distance of ``zone_temp_c`` below
    ``heating_setpoint_c`` or above ``cooling_setpoint_c``, times the step length in hours."""
    temp = records["zone_temp_c"].to_numpy(dtype=float)
    below = np.maximum(records["heating_setpoint_c"].to_numpy(dtype=float) - temp, 0.0)
    above = np.maximum(temp - records["cooling_setpoint_c"].to_numpy(dtype=float), 0.0)
    occupied = records["occupied"].to_numpy() > 0
    return pd.Series((below + above) * occupied * step_hours, index=records.index)
