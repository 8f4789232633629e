"""Validation runs as the store records them: simulation results turned into store frames."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import pandas as pd

from bsel.sim import SimulationResult
from bsel.store import schema as store_schema

__all__ = ["result_to_store", "timeseries_frame", "zone_frame", "zone_frame_from_kpis"]


def timeseries_frame(records: pd.DataFrame) -> pd.DataFrame:
    """The runner's records reduced to the store's time-series columns, with ``hvac_kwh``: the zone's share of
    the building's HVAC energy in the step (kWh; the sum of its carrier-group shares ``zone_<group>_kwh``)."""
    shares = [c for c in records.columns if c.startswith("zone_") and c.endswith("_kwh")]
    if shares and "hvac_kwh" not in records.columns:
        records = records.assign(hvac_kwh=records[shares].sum(axis=1))
    cols = [c for c in store_schema.TIMESERIES_COLUMNS if c in records.columns]
    frame = records.loc[:, cols].copy()
    for c in ("occupied", "hvac_on"):
        if c in frame:
            frame[c] = frame[c].astype(bool)
    return frame


def zone_frame_from_kpis(zone_kpis: pd.DataFrame) -> pd.DataFrame:
    """A per-zone KPI frame (with a ``policy_id`` column, NaN/None for default zones) in the store's columns."""
    zk = zone_kpis.copy()
    if "policy_id" not in zk:
        zk["policy_id"] = None
    zk["policy_id"] = zk["policy_id"].astype(object).where(zk["policy_id"].notna(), None)
    return zk[[c for c in store_schema.ZONE_RESULT_COLUMNS if c in zk.columns]]


def zone_frame(result: SimulationResult, policy_ids: Sequence[str | None] | Mapping[str, str | None]) -> pd.DataFrame:
    """Per-zone results in the store's columns, with the policy each zone ran (``None``: default)."""
    zk = result.zone_kpis.copy()
    if isinstance(policy_ids, Mapping):
        zk["policy_id"] = zk["zone"].map(lambda z: policy_ids.get(z))
    else:
        by_zone = dict(zip(result.records["zone"].unique(), policy_ids, strict=False))
        zk["policy_id"] = zk["zone"].map(by_zone)
    return zone_frame_from_kpis(zk)


def result_to_store(
    store,
    run_id: str,
    result: SimulationResult,
    policy_ids: Sequence[str | None] | Mapping[str, str | None],
    *,
    timeseries: bool = True,
) -> None:
    """``finish_run`` with a simulation result: its KPIs, per-zone results and (optionally) its time series."""
    store.finish_run(
        run_id,
        result.kpis.to_dict(),
        zone_frame(result, policy_ids),
        timeseries_frame(result.records) if timeseries else None,
    )
