"""Meters read more coarsely than the 15-minute step (hourly or daily gas): how their energy is spread over the
steps of each reading interval (``docs/IMPORT.md``, "Which meters each objective needs").

:func:`bsel.logs.resample.to_steps` first spreads every reading interval evenly over the steps it covers (a linear
interpolation of the running total). With the ``"heating"`` rule (:data:`DEFAULT_SPREAD`), the meters of the
heating carriers (:data:`HEATING_CARRIERS`) are spread again, interval by interval, in proportion to a heating
demand proxy the logs have (:func:`heating_proxy`): the share of the zones whose air loop runs in the step times
the heating degrees below :data:`HEATING_BASE_C` of the outdoor temperature. Each reading interval keeps its
energy exactly; an interval where the proxy is unknown at a step or 0 at every step, one whose steps are not all
observed and one that reaches past the logged period keep the even spread. Electricity and district cooling stay
even.

Why that proxy: on two simulated January days (10-11) of the bundled buildings under their own controllers, daily
gas readings spread by it are nearer the simulated per-step gas than the even spread (B_SF 0.82 against 1.16 of
the gas, C 0.53 against 1.03, as sum |error| / sum gas), and hourly ones no further (0.20 against 0.21, 0.13
against 0.14): ``python scripts/meter_spread_study.py`` prints them (:mod:`bsel.experiments.meter_spread`). The
office B_SF burns its gas in the air handlers' gas coils, the school C in those and in a boiler serving hot-water
reheat, so the zones' reheat is no proxy for the office's gas; the heating degrees of the running air loops are
one for both.
"""

from __future__ import annotations

import numpy as np

from bsel.logs.resample import StepValues

__all__ = [
    "DEFAULT_SPREAD",
    "HEATING_BASE_C",
    "HEATING_CARRIERS",
    "SPREAD_RULES",
    "heating_proxy",
    "spread_by_weights",
    "spread_rule_text",
]

#: How a coarse meter reading is spread over its steps: ``"heating"`` (the heating carriers in proportion to
#: :func:`heating_proxy`, the others evenly) or ``"even"`` (every carrier evenly).
SPREAD_RULES: tuple[str, ...] = ("heating", "even")
DEFAULT_SPREAD = "heating"
#: The carrier groups whose coarse readings the ``"heating"`` rule spreads by the heating proxy.
HEATING_CARRIERS: tuple[str, ...] = ("natural_gas", "district_heating", "other_fuels")
#: Base temperature of the heating degrees of :func:`heating_proxy` (degC; 18 degC = 65 degF, the usual
#: heating-degree-day base).
HEATING_BASE_C = 18.0
_TOL_H = 1e-9  # hours: reading and step times closer than this are the same time


def heating_proxy(outdoor_temp_c: np.ndarray, hvac_on: np.ndarray) -> np.ndarray:
    """``[K]`` the heating demand proxy of each step: the share of the zones whose air loop runs in the step
    (``hvac_on [K, Z]``, 0/1, NaN where unknown) times ``max(0, HEATING_BASE_C - outdoor_temp_c [K])`` (K).
    NaN where either input is unknown."""
    t = np.asarray(outdoor_temp_c, dtype=np.float64)
    on = np.asarray(hvac_on, dtype=np.float64)
    share = on.mean(axis=1) if on.ndim == 2 else on
    return share * np.maximum(0.0, HEATING_BASE_C - t)


def spread_rule_text(rule: str, group: str) -> str:
    """The report's words for how a coarse reading of carrier ``group`` is spread under ``rule``."""
    if rule == "heating" and group in HEATING_CARRIERS:
        return (
            "a reading coarser than 15 min is spread over its steps in proportion to the heating proxy (share of "
            f"zones whose air loop runs x max(0, {HEATING_BASE_C:g} degC - outdoor temperature)), evenly within an "
            "interval where that proxy is 0 or unknown; each reading interval keeps its energy"
        )
    return "a reading coarser than 15 min is spread evenly over its steps; each reading interval keeps its energy"


def spread_by_weights(sv: StepValues, weights: np.ndarray, step_h: float) -> int:
    """Spread each coarse reading interval of a meter again, in proportion to ``weights [K]`` times each step's
    overlap with the interval; returns how many intervals were spread so.

    ``sv`` is the meter on the step grid as :func:`bsel.logs.resample.to_steps` made it (with its ``readings``),
    changed in place. An interval longer than a step, lying within the grid, whose overlapping steps are all
    observed and whose weights there are finite with a positive sum, gets ``E_i * w_k o_ik / sum_k(w_k o_ik)`` in
    step ``k`` (``E_i`` its energy, ``o_ik`` the overlap in hours); every other interval keeps its even share
    ``E_i * o_ik / span_i``. A step's value is the sum of its intervals' parts, so the energy of each interval,
    and the total, are kept (to float64 rounding).
    """
    if sv.readings is None:
        raise ValueError("spread_by_weights needs a meter's StepValues (with its readings)")
    t, cum = sv.readings
    n = len(sv.values)
    w_all = np.asarray(weights, dtype=np.float64)
    if w_all.shape != (n,):
        raise ValueError(f"weights must be [K] with K = {n}, got shape {w_all.shape}")
    bounds = np.arange(n + 1, dtype=np.float64) * step_h
    energy, span = np.diff(cum), np.diff(t)

    def overlap(i: int) -> tuple[np.ndarray, np.ndarray]:
        a, b = t[i], t[i + 1]
        k0 = max(int(np.searchsorted(bounds, a, side="right")) - 1, 0)
        k1 = min(int(np.searchsorted(bounds, b, side="left")), n)
        ks = np.arange(k0, k1)
        ov = np.minimum(bounds[ks + 1], b) - np.maximum(bounds[ks], a)
        keep = ov > _TOL_H
        return ks[keep], ov[keep]

    weighted: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    touched = np.zeros(n, dtype=bool)
    for i in np.flatnonzero(span > step_h + _TOL_H):
        if t[i] < bounds[0] - _TOL_H or t[i + 1] > bounds[-1] + _TOL_H:
            continue  # reaches past the grid: the part outside cannot be weighed
        ks, ov = overlap(int(i))
        if not len(ks) or not sv.observed[ks].all():
            continue
        w = w_all[ks] * ov
        if not np.all(np.isfinite(w)) or not w.sum() > 0:
            continue
        weighted[int(i)] = (ks, w / w.sum())
        touched[ks] = True
    if not weighted:
        return 0
    # rebuild the touched steps from every interval that overlaps them (a step may straddle two readings)
    lo = int(np.searchsorted(t, bounds[np.flatnonzero(touched)[0]], side="right")) - 1
    hi = int(np.searchsorted(t, bounds[np.flatnonzero(touched)[-1] + 1], side="left"))
    new = np.zeros(n)
    for i in range(max(lo, 0), min(hi, len(energy))):
        if i in weighted:
            ks, share = weighted[i]
        else:
            ks, ov = overlap(i)
            share = ov / span[i] if span[i] > 0 else np.zeros(len(ks))
        sel = touched[ks]
        np.add.at(new, ks[sel], energy[i] * share[sel])
    sv.values[touched] = new[touched]
    return len(weighted)
