"""Trend samples -> values per 15-minute step, by the point's role, and the gaps between them.

Rules (``docs/IMPORT.md``); a step is ``[t, t + 15 min)`` in standard time:

- ``mean`` (temperatures, humidity, flows, irradiance): the mean of the samples in the step;
- ``last`` (setpoints, commands, flags): the last sample in the step;
- ``integrate`` (power): each sample holds until the next one (the last for the median sample interval), and the
  step's energy is the integral of that staircase over the step;
- ``meter`` (a cumulative reading, or energy per reading interval): the running total is interpolated linearly
  at the step bounds and the step's energy is the difference; a reading interval longer than a step spreads its
  energy evenly over the steps it covers (flagged as spread).

A change-of-value point (series ``cov``) holds each value until the next; it is expanded to one-minute samples
first. A step without a sample is missing; :func:`fill_gaps` fills short runs of missing steps and flags them.
"""

from __future__ import annotations

import numpy as np

from bsel.logs.schema import STEP_MINUTES

__all__ = ["StepValues", "fill_gaps", "to_steps"]

_STEP = np.timedelta64(STEP_MINUTES, "m")
_HOUR = np.timedelta64(3600, "s")


class StepValues:
    """One point on the step grid: ``values [K]`` (NaN where missing), ``observed [K]``, ``spread [K]`` (a meter
    reading coarser than the step was spread), ``filled [K]`` (set by :func:`fill_gaps`); for a meter,
    ``readings``: its reading times ``[M]`` (hours from the grid's first step) and running totals ``[M]`` (the
    unit of ``values``), from which :func:`bsel.logs.meters.spread_by_weights` spreads a coarse reading again."""

    def __init__(
        self,
        values: np.ndarray,
        observed: np.ndarray,
        spread: np.ndarray | None = None,
        readings: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        self.values = values
        self.observed = observed
        self.spread = np.zeros(len(values), dtype=bool) if spread is None else spread
        self.filled = np.zeros(len(values), dtype=bool)
        self.readings = readings


def _hours(times: np.ndarray, origin: np.datetime64) -> np.ndarray:
    return (times - origin) / _HOUR


def _expand_cov(times: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    minute = np.timedelta64(1, "m")
    grid = np.arange(times[0].astype("datetime64[m]"), times[-1].astype("datetime64[m]") + minute, minute)
    grid = grid.astype("datetime64[ns]")
    idx = np.searchsorted(times, grid, side="right") - 1
    return grid, values[idx]


def to_steps(
    times: np.ndarray,
    values: np.ndarray,
    rule: str,
    series: str,
    grid: np.ndarray,
    *,
    max_meter_interval: np.timedelta64,
) -> StepValues:
    """Values of one point (canonical units) on ``grid`` (datetime64[ns] step starts ``[K]``) by ``rule``.

    ``series`` is the point map's ``sampled``, ``cov``, ``cumulative`` or ``interval``. Energies come out per
    step in the unit of ``values`` times hours (kW -> kWh), other quantities in their own unit.
    """
    n = len(grid)
    if series == "cov" and len(times):
        times, values = _expand_cov(times, values)
    origin = grid[0]
    bounds = np.append(grid, grid[-1] + _STEP)
    out = np.full(n, np.nan)
    if rule in ("mean", "last", "integrate"):
        k = ((times - origin) // _STEP).astype(np.int64)
        inside = (k >= 0) & (k < n)
        counts = np.bincount(k[inside], minlength=n)
        observed = counts > 0
        if rule == "mean":
            sums = np.bincount(k[inside], weights=values[inside], minlength=n)
            out[observed] = sums[observed] / counts[observed]
        elif rule == "last":
            out[k[inside]] = values[inside]  # later samples overwrite earlier ones: the last in each step
        else:
            step_h = np.diff(_hours(times, origin))
            tail = np.median(step_h) if len(step_h) else STEP_MINUTES / 60
            t_h = np.append(_hours(times, origin), _hours(times[-1:], origin) + tail)
            cum = np.concatenate([[0.0], np.cumsum(values * np.diff(t_h))])
            b_h = _hours(bounds, origin)
            energy = np.diff(np.interp(b_h, t_h, cum))
            covered = (b_h[:-1] >= t_h[0]) & (b_h[1:] <= t_h[-1])
            observed &= covered
            out[observed] = energy[observed]
        return StepValues(out, observed)
    # meters
    t_h = _hours(times, origin)
    if series == "interval":  # energy of [t_i, t_i+1), the last for the median interval
        tail = np.median(np.diff(t_h)) if len(t_h) > 1 else STEP_MINUTES / 60
        t_h = np.append(t_h, t_h[-1] + tail)
        cum = np.concatenate([[0.0], np.cumsum(values)])
    else:
        cum = values
    b_h = _hours(bounds, origin)
    energy = np.diff(np.interp(b_h, t_h, cum))
    covered = (b_h[:-1] >= t_h[0]) & (b_h[1:] <= t_h[-1])
    # the reading interval around each step: bracketing readings of its start and end
    lo = np.clip(np.searchsorted(t_h, b_h[:-1], side="right") - 1, 0, len(t_h) - 1)
    hi = np.clip(np.searchsorted(t_h, b_h[1:], side="left"), 0, len(t_h) - 1)
    span = t_h[hi] - t_h[lo]
    limit = max_meter_interval / _HOUR
    observed = covered & (span <= limit + 1e-9)
    spread = observed & (span > STEP_MINUTES / 60 + 1e-9)
    out[observed] = energy[observed]
    return StepValues(out, observed, spread, readings=(np.asarray(t_h, dtype=np.float64), np.asarray(cum, float)))


def fill_gaps(sv: StepValues, max_steps: int, rule: str) -> list[tuple[int, int, bool]]:
    """Fill each run of missing steps between two observed ones that is at most ``max_steps`` long.

    Temperatures, flows, energies (``mean``, ``integrate``, ``meter``): linear interpolation between the
    neighbouring steps; setpoints, commands, flags (``last``): the previous value. Filled steps are flagged in
    ``sv.filled``. Returns every run of missing steps ``(first, last, filled)`` (step indices), including those
    at the edges of the point's period, which are never filled.
    """
    miss = ~sv.observed
    runs: list[tuple[int, int, bool]] = []
    if not miss.any():
        return runs
    edges = np.flatnonzero(np.diff(np.concatenate([[0], miss.astype(np.int8), [0]])))
    obs = np.flatnonzero(sv.observed)
    for a, b in zip(edges[::2], edges[1::2] - 1, strict=True):
        inner = a > 0 and b < len(miss) - 1
        if inner and b - a + 1 <= max_steps and len(obs):
            if rule == "last":
                sv.values[a : b + 1] = sv.values[a - 1]
            else:
                sv.values[a : b + 1] = np.interp(np.arange(a, b + 1), [a - 1, b + 1], sv.values[[a - 1, b + 1]])
            sv.filled[a : b + 1] = True
            runs.append((int(a), int(b), True))
        else:
            runs.append((int(a), int(b), False))
    return runs
