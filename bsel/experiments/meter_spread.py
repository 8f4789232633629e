"""How near the simulated per-step gas a coarse gas meter spread over its steps comes, by the rules of
:mod:`bsel.logs.meters` (``docs/IMPORT.md``, "Which meters each objective needs").

A bundled building runs its own controller over a few days; its building gas per step (the sum of the zones'
``zone_natural_gas_kwh``) is read as a cumulative meter every ``hours`` hours, turned into steps by the importer's
own :func:`bsel.logs.resample.to_steps` (the even spread) and spread again by :func:`bsel.logs.meters.spread_by_weights`
with the heating proxy of the run's outdoor temperature and air-loop status (the ``"heating"`` rule). The error of
each is ``sum_k |spread_k - gas_k| / sum_k gas_k`` over the steps (0: the simulated steps exactly; 2: nothing in
common), and every reading interval's energy is kept by both rules.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from bsel.buildings import get_building
from bsel.logs.meters import heating_proxy, spread_by_weights
from bsel.logs.resample import to_steps
from bsel.logs.schema import STEP_MINUTES
from bsel.sim import PatchOptions, build_runner

__all__ = ["meter_spread_study", "spread_markdown"]


def _spread_errors(stamps, gas: np.ndarray, proxy: np.ndarray, hours: float) -> dict[str, float]:
    n = len(gas)
    per = int(round(hours * 60 / STEP_MINUTES))
    marks = np.arange(0, n + 1, per)
    step = np.timedelta64(STEP_MINUTES, "m")
    grid = np.asarray(stamps, dtype="datetime64[ns]")
    times = (grid[0] + marks * step).astype("datetime64[ns]")
    cum = np.concatenate([[0.0], np.cumsum(gas)])[marks]
    sv = to_steps(times, cum, "meter", "cumulative", grid, max_meter_interval=np.timedelta64(int(hours * 3600), "s"))
    even = sv.values.copy()
    spread_by_weights(sv, proxy, STEP_MINUTES / 60)
    covered = np.isfinite(even)
    total = gas[covered].sum()
    return {
        "even": float(np.abs(even[covered] - gas[covered]).sum() / total),
        "heating": float(np.abs(sv.values[covered] - gas[covered]).sum() / total),
        "kept": float(max(abs(even[covered].sum() - total), abs(sv.values[covered].sum() - total)) / total),
    }


def meter_spread_study(
    buildings: Sequence[str] = ("B_SF", "C"), start: str = "01-10", days: int = 2, hours: Sequence[float] = (1, 24)
) -> pd.DataFrame:
    """One row per building and reading interval: ``building, hours, gas_kwh, even, heating, kept`` (the two
    rules' errors and the largest relative difference of a rule's total from the simulated one)."""
    rows = []
    for key in buildings:
        spec = get_building(key)
        records = pd.DataFrame(build_runner(spec, PatchOptions(start=start, days=days)).run().records)
        by = records.groupby("timestamp", sort=True)
        gas = by["zone_natural_gas_kwh"].sum().to_numpy()
        on = records.pivot(index="timestamp", columns="zone", values="hvac_on").sort_index().to_numpy(float)
        proxy = heating_proxy(by["outdoor_temp_c"].first().to_numpy(), on)
        stamps = pd.to_datetime(by["outdoor_temp_c"].first().index).to_numpy()
        for h in hours:
            rows.append(
                {"building": key, "hours": h, "gas_kwh": float(gas.sum()), **_spread_errors(stamps, gas, proxy, h)}
            )
    return pd.DataFrame(rows)


def spread_markdown(table: pd.DataFrame, start: str, days: int) -> str:
    """The study as the Markdown table of docs/IMPORT.md."""
    lines = [
        f"| building | gas read every | gas ({days} days from {start}) | even spread | heating proxy |",
        "|---|---|---|---|---|",
    ]
    for r in table.itertuples(index=False):
        every = f"{r.hours:g} h"
        lines.append(f"| {r.building} | {every} | {r.gas_kwh:,.1f} kWh | {r.even:.3f} | {r.heating:.3f} |")
    return "\n".join(lines)
