"""Policy rotation (Algorithm 1) over two 1-day "months" with real EnergyPlus runs: an injected selection and
the real two-step selection; period helpers."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

import bsel
from bsel.buildings import get_building
from bsel.logs import load_logs
from bsel.selection import Assignment, Selection, SelectionConfig
from bsel.store import ResultsStore
from bsel.validation.rotation import (
    calendar_periods,
    make_selector,
    month_periods,
    oracle_pick,
    rotate_policies,
    sum_kpis,
)

SAMPLE_LOGS = Path(bsel.__file__).resolve().parents[1] / "sample_logs" / "B_Denver_jan.csv"
PERIODS = [("01-03", 1), ("01-04", 1)]


def test_period_helpers():
    assert month_periods([1, 2]) == [("01-01", 31), ("02-01", 28)]
    assert month_periods([4], days_per_month=3, first_day=2) == [("04-02", 3)]
    assert month_periods([1, 4, 10], days_per_month=2, first_day="monday") == [("01-02", 2), ("04-03", 2), ("10-02", 2)]
    assert calendar_periods("01-30", 5) == [("01-30", 2), ("02-01", 3)]
    with pytest.raises(ValueError, match="month"):
        month_periods([13])
    total = sum_kpis([{"total_kwh": 1.0, "floor_area_m2": 2.0}, {"total_kwh": 3.0, "floor_area_m2": 2.0}])
    assert total["total_kwh"] == 4.0 and total["total_kwh_m2"] == 2.0 and total["floor_area_m2"] == 2.0


def test_rotation_with_injected_selection(tiny_library, tmp_path):
    spec = get_building("B_Denver")
    seen = []

    def select_fn(logs, zones):
        seen.append(logs)
        policy = tiny_library.ids[len(seen) - 1]  # a different policy each period
        return Assignment({z: policy for z in zones[:3]})

    initial_logs = load_logs(SAMPLE_LOGS)
    store = ResultsStore(tmp_path / "bsel.duckdb")
    res = rotate_policies(
        spec, tiny_library, periods=PERIODS, logs=initial_logs, select_fn=select_fn, store=store, keep_records=True
    )
    assert len(seen) == 2 and seen[0] is initial_logs
    # the second selection read the first period's simulated logs
    assert str(seen[1].start) == "2017-01-03 00:00:00" and seen[1].days == pytest.approx(1.0)
    zones = spec.load().zone_names
    assert [a[zones[0]] for a in res.assignments] == [tiny_library.ids[0], tiny_library.ids[1]]
    assert all(res.assignments[0][z] is None for z in zones[3:])
    rec = res.results[0].records
    on = rec[(rec["zone"] == zones[0]) & (rec["hvac_on"] == 1)]
    logged = seen[1].frame
    logged = logged[(logged["zone"] == zones[0]) & (logged["hvac_on"] == 1)]
    assert logged["action"].to_numpy() == pytest.approx(on["action"].to_numpy(), abs=1e-5)
    # KPIs: per period and summed; every period is a stored run of the group
    assert len(res.period_kpis) == 2
    assert res.kpis["total_kwh"] == pytest.approx(res.period_kpis["total_kwh"].sum())
    runs = store.list_runs(group_id=res.group_id)
    assert len(runs) == 2 and set(runs["status"]) == {"done"} and set(runs["kind"]) == {"rotation"}
    zr = store.zone_results(res.run_ids[1]).set_index("zone")
    assert zr.loc[zones[0], "policy_id"] == tiny_library.ids[1]
    assert res.to_dict()["assignments"] == res.assignments


def test_rotation_with_real_selection_and_new_reward(tiny_library):
    spec = get_building("B_Denver")
    config = SelectionConfig(n_bootstrap=0, k_clusters=2, n_representatives=1)
    base = make_selector(tiny_library, config, reward="heating+cooling")
    calls = []

    def two_zones(logs, zones):
        sel = base(logs, ["Core_mid", "Core_top"])
        calls.append(sel)
        return sel

    res = rotate_policies(spec, tiny_library, periods=PERIODS, logs=load_logs(SAMPLE_LOGS), select_fn=two_zones)
    assert len(calls) == 2
    assert all(c.config.reward == "heating+cooling" for c in calls)
    for sel, assignment in zip(calls, res.assignments, strict=True):
        assert assignment["Core_mid"] == sel.zones["Core_mid"].policy_id
        assert assignment["Core_bottom"] is None


def test_oracle_pick_takes_best_true_value_of_top_k():
    truth = pd.DataFrame(
        {"policy_id": ["a", "b", "c", "a"], "zone": ["z1", "z1", "z1", "z2"], "value": [-5.0, -1.0, -0.5, -2.0]}
    )

    def ranked(ids):
        return [{"policy_id": p, "policy_index": i, "rank": i + 1} for i, p in enumerate(ids)]

    sel = Selection.from_dict(
        {
            "format": "bsel-selection/1",
            "zones": {
                "z1": {"policy_id": "a", "policy_index": 0, "cluster": 0, "n_clusters": 1, "top_k": ranked("abc")},
                "z2": {"policy_id": "d", "policy_index": 3, "cluster": 0, "n_clusters": 1, "top_k": ranked("d")},
            },
        }
    )
    assert oracle_pick(truth, k=2)(sel) == Assignment({"z1": "b", "z2": "d"})
    assert oracle_pick(truth, k=5)(sel) == Assignment({"z1": "c", "z2": "d"})
