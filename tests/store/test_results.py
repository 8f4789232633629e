"""ResultsStore against a real DuckDB file: round trips, the run life cycle, killed and concurrent processes,
atomicity, ground truth and the schema version."""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import pickle
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import duckdb
import numpy as np
import pandas as pd
import pytest

import bsel
from bsel.provenance import code_version
from bsel.store import SCHEMA_VERSION, NotFoundError, ResultsStore, StoreError
from bsel.store import schema as store_schema

REPO_ROOT = Path(bsel.__file__).resolve().parents[1]
ZONES = ("Core_ZN", "Perimeter_ZN_1")
KPIS = {
    "hvac_electricity_kwh": 120.5,
    "gas_kwh": 340.25,
    "total_kwh": 460.75,
    "hvac_electricity_kwh_m2": 0.24,
    "gas_kwh_m2": 0.68,
    "total_kwh_m2": 0.92,
    "discomfort_kh": 3.5,
    "hours_outside_1k": 1.25,
    "reheat_kwh": 300.0,
    "cooling_kwh": 10.0,
    "fan_kwh": 50.0,
    "floor_area_m2": 500.0,
    "sim_seconds": 12.0,
    "district_heating_kwh": 0.0,
    "district_cooling_kwh": 0.0,
    "other_fuels_kwh": 0.0,
    "heating_kwh": 380.0,
    "pumps_kwh": 5.0,
    "heat_rejection_kwh": 0.75,
    "humidification_kwh": 0.0,
    "heat_recovery_kwh": 0.0,
    "discomfort_total_kh": 7.0,
    "ventilation_short_h": 1.5,
    "ventilation_worst_shortfall": 0.2,
}


@dataclasses.dataclass(frozen=True)
class _Config:
    days: int = 2
    library: Path = Path("policy_library")
    seed: int = 7


def make_zone_results(zones=ZONES) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "zone": list(zones),
            "policy_id": [f"p{i}" for i in range(len(zones))],
            "reheat_kwh": np.arange(len(zones), dtype=float) + 1.5,
            "cooling_kwh": 2.0,
            "discomfort_kh": 0.5,
            "hours_outside_1k": 0.25,
            "mean_action": 0.4,
            "hvac_kwh": 9.0,
            "reheat_carrier": "electricity",
            "ventilation_short_h": 0.75,
            "ventilation_worst_shortfall": 0.1,
        }
    )


def make_timeseries(steps: int, zones=ZONES, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    stamps = pd.date_range("2017-01-02", periods=steps, freq="15min").strftime("%Y-%m-%d %H:%M")
    n = steps * len(zones)
    return pd.DataFrame(
        {
            "timestamp": np.tile(stamps, len(zones)),
            "zone": np.repeat(zones, steps),
            "action": rng.uniform(0.1, 1.0, n),
            "zone_temp_c": rng.normal(21, 1, n),
            "reheat_kwh": rng.uniform(0, 2, n),
            "cooling_kwh": rng.uniform(0, 1, n),
            "fan_kwh": rng.uniform(0, 0.5, n),
            "heating_setpoint_c": 21.0,
            "cooling_setpoint_c": 24.0,
            "occupied": rng.integers(0, 2, n),
            "hvac_on": rng.integers(0, 2, n),
        }
    )


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO_ROOT), os.environ.get("PYTHONPATH", "")])}


@pytest.fixture
def store(tmp_path) -> ResultsStore:
    return ResultsStore(tmp_path / "sub" / "bsel.duckdb")


def test_open_creates_folder_and_schema(tmp_path):
    path = tmp_path / "a" / "b" / "bsel.duckdb"
    store = ResultsStore(path)
    assert path.exists()
    assert store.schema_version() == SCHEMA_VERSION == 5
    assert ResultsStore(path).schema_version() == 5  # reopening is a no-op
    assert pickle.loads(pickle.dumps(store)).path == path


def test_run_round_trip(store):
    series = make_timeseries(96)
    run_id = store.start_run("validation", "office", "default", _Config(), label="Jan", group_id="g1")
    run = store.get_run(run_id)
    assert run["status"] == "running"
    assert run["pid"] == os.getpid() and run["host"] and run["created_at"] is not None
    assert run["kpis"] is None and run["finished_at"] is None
    assert run["config"] == {"days": 2, "library": "policy_library", "seed": 7}
    assert run["code_version"] == code_version() and bsel.__version__ in run["code_version"]

    store.finish_run(run_id, KPIS, make_zone_results(), series)

    run = store.get_run(run_id)
    assert run["status"] == "done" and run["error"] is None and run["finished_at"] >= run["created_at"]
    assert run["kpis"] == pytest.approx({**KPIS, "energy_accounting": store_schema.ENERGY_ACCOUNTING})
    assert run["label"] == "Jan" and run["group_id"] == "g1" and run["controller"] == "default"

    zones = store.zone_results(run_id)
    pd.testing.assert_frame_equal(zones, make_zone_results(), check_dtype=False)

    back = store.timeseries(run_id)
    assert len(back) == len(series)
    expected = series.sort_values(["zone", "timestamp"]).reset_index(drop=True)
    assert list(back.columns) == list(store_schema.TIMESERIES_COLUMNS)
    assert (back["timestamp"].dt.strftime("%Y-%m-%d %H:%M") == expected["timestamp"]).all()
    np.testing.assert_allclose(back["action"], expected["action"])
    np.testing.assert_allclose(back["zone_temp_c"], expected["zone_temp_c"])
    assert (back["occupied"].astype(int) == expected["occupied"]).all()
    one = store.timeseries(run_id, zone=ZONES[1])
    assert len(one) == 96 and set(one["zone"]) == {ZONES[1]}
    assert one["timestamp"].is_monotonic_increasing


def test_list_runs_and_kpis(store):
    a = store.start_run("validation", "office", "default", {}, group_id="g")
    b = store.start_run("validation", "office", "selected", {}, group_id="g")
    c = store.start_run("ground_truth", "school", "policy:p3", {"zone": "Z"})
    store.finish_run(a, {"total_kwh": 10.0}, make_zone_results())
    store.finish_run(b, {"total_kwh": 8.0}, make_zone_results(), None)

    assert set(store.list_runs()["run_id"]) == {a, b, c}
    assert set(store.list_runs(kind="validation")["run_id"]) == {a, b}
    assert list(store.list_runs(building="school")["run_id"]) == [c]
    assert list(store.list_runs(status="running")["run_id"]) == [c]
    assert set(store.list_runs(group_id="g")["run_id"]) == {a, b}
    with pytest.raises(StoreError, match="status must be one of"):
        store.list_runs(status="finished")

    kpis = store.kpis([b, c, a])  # c has no KPIs yet: no row; order as asked
    assert list(kpis["run_id"]) == [b, a]
    assert list(kpis["total_kwh"]) == [8.0, 10.0]
    assert list(kpis["controller"]) == ["selected", "default"]
    assert kpis["gas_kwh"].isna().all()
    assert len(store.kpis(a)) == 1 and store.kpis([]).empty
    assert store.timeseries(a).empty


def test_unknown_ids_raise(store):
    for call in (store.get_run, store.zone_results, store.timeseries, store.get_selection):
        with pytest.raises(NotFoundError, match="no "):
            call("nope")
    with pytest.raises(NotFoundError):
        store.finish_run("nope", {}, make_zone_results())
    with pytest.raises(NotFoundError):
        store.fail_run("nope", "x")


def test_fail_run(store):
    run_id = store.start_run("validation", "office", "selected", {})
    store.fail_run(run_id, "EnergyPlus severe error: bad schedule")
    run = store.get_run(run_id)
    assert run["status"] == "failed" and run["error"] == "EnergyPlus severe error: bad schedule"
    assert run["finished_at"] is not None
    with pytest.raises(StoreError, match="is 'failed', not 'running'"):
        store.finish_run(run_id, KPIS, make_zone_results())
    done = store.start_run("validation", "office", "default", {})
    store.finish_run(done, KPIS, make_zone_results())
    with pytest.raises(StoreError, match="already 'done'"):
        store.fail_run(done, "too late")
    with pytest.raises(StoreError, match="not 'running'"):
        store.finish_run(done, KPIS, make_zone_results())  # no second set of rows
    assert len(store.zone_results(done)) == len(ZONES)


def test_track_run(store):
    with store.track_run("validation", "office", "default", {}) as run:
        run.finish(KPIS, make_zone_results(), make_timeseries(4))
    assert store.get_run(run.run_id)["status"] == "done"

    with pytest.raises(ZeroDivisionError), store.track_run("validation", "office", "selected", {}) as run:
        1 / 0  # noqa: B018
    assert store.get_run(run.run_id)["status"] == "failed"
    assert store.get_run(run.run_id)["error"].startswith("ZeroDivisionError")

    with store.track_run("validation", "office", "selected", {}) as run:
        pass
    assert store.get_run(run.run_id)["error"] == "ended without results"


def test_killed_process_becomes_failed(store):
    script = textwrap.dedent(
        f"""
        import os, sys
        from bsel.store import ResultsStore
        run_id = ResultsStore({str(store.path)!r}).start_run("validation", "office", "selected", {{}})
        print(run_id, flush=True)
        os.kill(os.getpid(), 9)
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=_env(), timeout=60)
    assert proc.returncode == -9, proc.stderr
    run_id = proc.stdout.strip()
    mine = store.start_run("validation", "office", "default", {})

    assert store.mark_stale_runs() == [run_id]
    run = store.get_run(run_id)
    assert run["status"] == "failed" and run["error"] == "process died"
    assert store.get_run(mine)["status"] == "running"  # this process is alive
    assert store.mark_stale_runs() == []
    assert list(store.list_runs(status="failed")["run_id"]) == [run_id]


def test_reused_pid_is_not_mistaken_for_the_run(store):
    run_id = store.start_run("validation", "office", "default", {})
    with duckdb.connect(str(store.path)) as con:  # the pid now belongs to a process started at another time
        con.execute("UPDATE runs SET pid_start = pid_start + 1 WHERE run_id = ?", [run_id])
    assert store.mark_stale_runs() == [run_id]
    other_host = store.start_run("validation", "office", "default", {})
    with duckdb.connect(str(store.path)) as con:  # a run on another machine cannot be checked: left alone
        con.execute("UPDATE runs SET host = 'elsewhere', pid = 999999999 WHERE run_id = ?", [other_host])
    assert store.mark_stale_runs() == []


def _writer(path: str, worker: int, n_runs: int, steps: int) -> None:
    store = ResultsStore(path)
    for i in range(n_runs):
        run_id = store.start_run("validation", "office", "selected", {"worker": worker, "i": i})
        store.finish_run(run_id, KPIS, make_zone_results(), make_timeseries(steps, seed=worker * 100 + i))


def test_concurrent_writer_processes(store):
    n_runs, steps = 5, 1500  # 3000 time-series rows per run
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_writer, args=(str(store.path), w, n_runs, steps)) for w in range(2)]
    for p in procs:
        p.start()
    reads = 0
    while any(p.is_alive() for p in procs):  # a reader (the app) polling at the same time
        store.list_runs()
        reads += 1
        time.sleep(0.05)
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    runs = store.list_runs()
    assert len(runs) == 2 * n_runs and (runs["status"] == "done").all() and reads > 0
    for run_id in runs["run_id"]:
        assert len(store.timeseries(run_id)) == steps * len(ZONES)
        assert len(store.zone_results(run_id)) == len(ZONES)
    assert len(store.kpis(runs["run_id"])) == 2 * n_runs


def _hold_lock(path: Path, seconds: float) -> subprocess.Popen:
    code = "import duckdb, sys, time; c = duckdb.connect(sys.argv[1]); print('locked', flush=True); "
    code += "time.sleep(float(sys.argv[2]))"
    proc = subprocess.Popen([sys.executable, "-c", code, str(path), str(seconds)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_waits_for_a_lock_then_times_out(store):
    holder = _hold_lock(store.path, 1.0)  # the store holds no connection between calls, so this succeeds
    try:
        start = time.monotonic()
        run_id = store.start_run("validation", "office", "default", {})  # waits for the holder to exit
        assert time.monotonic() - start > 0.3
    finally:
        holder.wait(30)
    assert store.get_run(run_id)["status"] == "running"

    holder = _hold_lock(store.path, 3.0)
    try:
        with pytest.raises(StoreError, match="stayed locked by another process for 0.3 s"):
            ResultsStore(store.path, lock_timeout=0.3).list_runs()
    finally:
        holder.kill()
        holder.wait(30)


def test_finish_run_is_atomic(store):
    run_id = store.start_run("validation", "office", "selected", {})
    bad = make_timeseries(50)
    bad.loc[70, "timestamp"] = "2017-13-45 99:99"  # passes the column checks, fails inside the transaction
    with pytest.raises(StoreError, match=f"finish run {run_id} failed.*timestamp"):
        store.finish_run(run_id, KPIS, make_zone_results(), bad)
    run = store.get_run(run_id)
    assert run["status"] == "running" and run["kpis"] is None
    assert store.zone_results(run_id).empty and store.timeseries(run_id).empty
    store.fail_run(run_id, "could not store results")  # what the caller does next
    assert store.get_run(run_id)["status"] == "failed"


@pytest.mark.parametrize(
    ("kpis", "zones", "series", "match"),
    [
        ({"total_kwh": 1.0, "energy": 2.0}, make_zone_results(), None, r"unknown KPI names \['energy'\]"),
        ({"total_kwh": "a lot"}, make_zone_results(), None, "KPI values must be numbers"),
        (KPIS, make_zone_results().drop(columns="zone"), None, r"lacks required columns \['zone'\]"),
        (KPIS, pd.concat([make_zone_results()] * 2), None, "one row per zone"),
        (KPIS, make_zone_results().assign(reheat=1.0), None, r"unknown columns \['reheat'\]"),
        (KPIS, make_zone_results(), make_timeseries(3).assign(temp=1.0), r"timeseries has unknown columns"),
        (KPIS, make_zone_results(), make_timeseries(3).drop(columns="timestamp"), "lacks required"),
        (KPIS, make_zone_results(), make_timeseries(3).assign(run_id="other"), "rows for other runs"),
        (
            KPIS,
            make_zone_results(),
            make_timeseries(3).assign(timestamp=pd.Timestamp("2017-01-02", tz="UTC")),
            "time-zone aware",
        ),
        (KPIS, [1, 2], None, "must be a pandas DataFrame"),
    ],
)
def test_finish_run_rejects_invalid_input(store, kpis, zones, series, match):
    run_id = store.start_run("validation", "office", "selected", {})
    with pytest.raises(StoreError, match=match):
        store.finish_run(run_id, kpis, zones, series)
    assert store.get_run(run_id)["status"] == "running" and store.zone_results(run_id).empty


def _gt(values, policies=("p0", "p1"), zones=ZONES, reward="heating", digest="d1") -> pd.DataFrame:
    rows = [
        {
            "building": "office",
            "period_start": "01-01",
            "days": 31,
            "protocol": "one-zone",
            "reward": reward,
            "policy_id": p,
            "policy_digest": f"{digest}-{p}",
            "zone": z,
            "value": v,
            "run_id": f"run-{p}-{z}",
        }
        for (p, z), v in zip([(p, z) for p in policies for z in zones], values, strict=True)
    ]
    return pd.DataFrame(rows)


def test_ground_truth_upsert_and_resume(store):
    setting = ("office", "01-01", 31, "one-zone", "heating")
    assert store.has_ground_truth(*setting) == set()
    assert store.put_ground_truth(_gt([-1.0, -2.0, -3.0, -4.0])) == 4
    assert store.has_ground_truth(*setting) == {(p, z) for p in ("p0", "p1") for z in ZONES}

    update = _gt([-10.0, -20.0], policies=("p1",))  # replaces p1's two values
    update = pd.concat([update, _gt([-5.0, -6.0], policies=("p2",)).drop(columns="run_id")])
    assert store.put_ground_truth(update) == 4
    truth = store.ground_truth(*setting)
    assert len(truth) == 6 and list(truth.columns) == ["policy_id", "zone", "value", "run_id", "policy_digest"]
    value = truth.set_index(["policy_id", "zone"])["value"]
    assert value[("p0", ZONES[0])] == -1.0 and value[("p1", ZONES[0])] == -10.0
    assert value[("p1", ZONES[1])] == -20.0 and value[("p2", ZONES[1])] == -6.0
    assert pd.isna(truth.set_index(["policy_id", "zone"])["run_id"][("p2", ZONES[0])])

    assert store.ground_truth("office", "01-01", 31, "one-zone", "heating+cooling").empty
    store.put_ground_truth(_gt([1.0, 2.0, 3.0, 4.0], reward="heating+cooling"))
    assert len(store.has_ground_truth("office", "01-01", 31, "one-zone", "heating+cooling")) == 4
    assert len(store.ground_truth(*setting)) == 6
    listing = store.list_ground_truth()
    assert list(listing["reward"]) == ["heating", "heating+cooling"]
    assert list(listing["n_values"]) == [6, 4]
    assert store.put_ground_truth(_gt([0.0] * 4).iloc[:0]) == 0


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda f: f.assign(protocol="some-zones"), "protocol must be one of"),
        (lambda f: f.assign(reward="cooling"), "reward must be one of"),
        (lambda f: f.assign(period_start="1-1"), "period_start must be 'MM-DD'"),
        (lambda f: f.assign(period_start="13-01"), "period_start must be 'MM-DD'"),
        (lambda f: f.assign(days=0), "days must be a positive integer"),
        (lambda f: f.assign(zone=ZONES[0]), "repeat a key"),
        (lambda f: f.drop(columns="value"), r"missing columns \['value'\]"),
        (lambda f: f.assign(extra=1), r"unknown columns \['extra'\]"),
        (lambda f: f.assign(value=np.nan), "missing values"),
        (lambda f: f.drop(columns="policy_digest"), r"missing columns \['policy_digest'\]"),
        (lambda f: f.assign(policy_digest=None), "missing values"),
        (lambda f: f.assign(policy_digest=" "), "policy_digest must be a non-empty string"),
        (lambda f: f.assign(policy_digest=7), "policy_digest must be a non-empty string"),
    ],
)
def test_put_ground_truth_rejects_invalid_rows(store, change, match):
    with pytest.raises(StoreError, match=match):
        store.put_ground_truth(change(_gt([-1.0, -2.0, -3.0, -4.0])))
    assert store.list_ground_truth().empty


def test_selections_and_delete_run(store):
    sel = store.save_selection("office", {"seed": 1, "path": Path("logs.csv")}, {"Core_ZN": "p3"})
    assert store.get_selection(sel)["options"] == {"seed": 1, "path": "logs.csv"}
    assert store.get_selection(sel)["result"] == {"Core_ZN": "p3"}
    assert list(store.list_selections(building="office")["selection_id"]) == [sel]
    assert store.list_selections(building="school").empty
    with pytest.raises(StoreError, match="must be a mapping"):
        store.save_selection("office", ["not", "a", "mapping"], {})
    with pytest.raises(StoreError, match="cannot be stored as JSON"):
        store.save_selection("office", {"f": object()}, {})

    run_id = store.start_run("ground_truth", "office", "policy:p0", {})
    with pytest.raises(StoreError, match="still running"):
        store.delete_run(run_id)
    store.finish_run(run_id, KPIS, make_zone_results(), make_timeseries(8))
    store.put_ground_truth(_gt([-1.0, -2.0, -3.0, -4.0]).assign(run_id=run_id))
    keep = store.start_run("ground_truth", "office", "policy:p1", {})
    store.delete_run(run_id)
    with pytest.raises(NotFoundError):
        store.get_run(run_id)
    assert store.kpis([run_id]).empty and store.list_ground_truth().empty
    assert list(store.list_runs()["run_id"]) == [keep]
    store.delete_run(keep, force=True)
    assert store.list_runs().empty


def test_ground_truth_is_keyed_by_the_weights_digest(store):
    """A policy id retrained (same id, new weights, digest d2) never sees the values of its old weights (d1)."""
    setting = ("office", "01-01", 31, "one-zone", "heating")
    old = {"p0": "d1-p0", "p1": "d1-p1"}
    new = {"p0": "d2-p0", "p1": "d2-p1"}
    store.put_ground_truth(_gt([-1.0, -2.0, -3.0, -4.0]))
    assert store.has_ground_truth(*setting, old) == {(p, z) for p in old for z in ZONES}
    assert store.has_ground_truth(*setting, new) == set()  # what a sweep of the retrained library skips: nothing
    assert store.ground_truth(*setting, new).empty
    assert store.list_ground_truth(digests=new).empty
    assert store.has_ground_truth(*setting, {"p0": "d1-p0"}) == {("p0", z) for z in ZONES}  # only the ids asked
    assert store.ground_truth(*setting, {}).empty

    store.put_ground_truth(_gt([-10.0, -20.0, -30.0, -40.0], digest="d2"))  # the retrained weights' values
    both = store.ground_truth(*setting)  # no digests: every version, for inspection
    assert len(both) == 8 and set(both["policy_digest"]) == set(old.values()) | set(new.values())
    for digests, values in ((old, [-1.0, -2.0, -3.0, -4.0]), (new, [-10.0, -20.0, -30.0, -40.0])):
        truth = store.ground_truth(*setting, digests)
        assert not truth.duplicated(["policy_id", "zone"]).any()
        assert sorted(truth["value"]) == sorted(values)
        assert set(truth["policy_digest"]) == set(digests.values())
    listing = store.list_ground_truth("office", new)
    assert list(listing[["n_policies", "n_zones", "n_values"]].iloc[0]) == [2, 2, 4]
    assert int(store.list_ground_truth("office")["n_values"].iloc[0]) == 8
    # an upsert under d2 replaces d2's value only
    store.put_ground_truth(_gt([-99.0, -20.0, -30.0, -40.0], digest="d2"))
    assert store.ground_truth(*setting, old)["value"].min() == -4.0
    assert store.ground_truth(*setting, new)["value"].min() == -99.0


class _Library:
    """What the store reads of a policy library: ``ids`` and ``policy_digests``."""

    ids = ["p0", "p1"]
    policy_digests = ("d1-p0", "d2-p1")


def test_ground_truth_digests_of_a_library_and_invalid_digests(store):
    setting = ("office", "01-01", 31, "one-zone", "heating")
    store.put_ground_truth(pd.concat([_gt([-1.0, -2.0], policies=("p0",)), _gt([-3.0, -4.0], ("p1",), digest="d2")]))
    truth = store.ground_truth(*setting, _Library())
    assert set(zip(truth["policy_id"], truth["policy_digest"], strict=True)) == {("p0", "d1-p0"), ("p1", "d2-p1")}
    for bad, match in (
        (["d1"], "must be a mapping policy_id -> digest or a policy library"),
        ({"p0": ""}, "non-empty digest strings"),
        ({"p0": None}, "non-empty digest strings"),
        ({0: "d1"}, "non-empty digest strings"),
    ):
        with pytest.raises(StoreError, match=match):
            store.ground_truth(*setting, bad)
        with pytest.raises(StoreError, match=match):
            store.has_ground_truth(*setting, bad)
        with pytest.raises(StoreError, match=match):
            store.list_ground_truth(digests=bad)


#: The ground_truth table of schema version 1, frozen (what a version-1 bsel created).
_V1_GROUND_TRUTH = """
    CREATE TABLE ground_truth (
        building     VARCHAR NOT NULL,
        period_start VARCHAR NOT NULL CHECK (regexp_full_match(period_start, '[0-1][0-9]-[0-3][0-9]')),
        days         INTEGER NOT NULL CHECK (days > 0),
        protocol     VARCHAR NOT NULL CHECK (protocol IN ('one-zone', 'all-zones')),
        reward       VARCHAR NOT NULL CHECK (reward IN ('heating', 'heating+cooling')),
        policy_id    VARCHAR NOT NULL,
        zone         VARCHAR NOT NULL,
        value        DOUBLE NOT NULL,
        run_id       VARCHAR,
        PRIMARY KEY (building, period_start, days, protocol, reward, policy_id, zone)
    )
"""


#: The KPI columns version 3 added (the 2 -> 3 migration), frozen.
_V3_KPI_COLUMNS = (
    "district_heating_kwh",
    "district_cooling_kwh",
    "other_fuels_kwh",
    "heating_kwh",
    "pumps_kwh",
    "heat_rejection_kwh",
    "humidification_kwh",
    "heat_recovery_kwh",
    "discomfort_total_kh",
    "energy_accounting",
)


#: The columns version 5 added to run_kpis and zone_results (the 4 -> 5 migration), frozen.
_V5_COLUMNS = ("ventilation_short_h", "ventilation_worst_shortfall")


def _make_v1_store(path: Path) -> str:
    """A version-1 file with a run, a selection and two ground-truth values; returns the run's id. The other
    tables are the same in versions 1 and 2, so they are made by the current code."""
    store = ResultsStore(path)
    run_id = store.start_run("ground_truth", "office", "policy:p0", {"days": 31})
    store.finish_run(run_id, KPIS, make_zone_results(), make_timeseries(4))
    store.save_selection("office", {"seed": 1}, {"Core_ZN": "p0"}, selection_id="sel-1")
    with duckdb.connect(str(path)) as con:
        con.execute("DROP TABLE ground_truth")
        con.execute(_V1_GROUND_TRUTH)
        con.execute(
            "INSERT INTO ground_truth VALUES ('office', '01-01', 31, 'one-zone', 'heating', 'p0', ?, -1.5, ?), "
            "('office', '01-01', 31, 'one-zone', 'heating', 'p0', ?, -2.5, NULL)",
            [ZONES[0], run_id, ZONES[1]],
        )
        for column in (*_V3_KPI_COLUMNS, *_V5_COLUMNS):  # run_kpis and zone_results as versions 1 and 2 had them
            con.execute(f"ALTER TABLE run_kpis DROP COLUMN {column}")
        for column in ("hvac_kwh", "reheat_carrier", *_V5_COLUMNS):
            con.execute(f'ALTER TABLE zone_results DROP COLUMN "{column}"')
        con.execute('ALTER TABLE timeseries DROP COLUMN "hvac_kwh"')  # as versions 1 to 3 had it
        con.execute("UPDATE schema_version SET version = 1")  # a fresh store records only its own version
    return run_id


def _table_shape(path: Path) -> list[tuple]:
    """Columns (name, type, nullable) and constraints of every table: what a migrated file must share with a
    fresh one."""
    with duckdb.connect(str(path)) as con:
        columns = con.execute(
            "SELECT table_name, column_index, column_name, data_type, is_nullable FROM duckdb_columns() "
            "WHERE database_name = current_database() ORDER BY ALL"
        ).fetchall()
        constraints = con.execute(
            "SELECT table_name, constraint_type, constraint_column_names, expression FROM duckdb_constraints() "
            "WHERE database_name = current_database() ORDER BY ALL"
        ).fetchall()
    return columns + constraints


def test_version_1_store_is_migrated_keeping_its_data(tmp_path):
    path = tmp_path / "v1.duckdb"
    run_id = _make_v1_store(path)
    with duckdb.connect(str(path)) as con:
        assert con.execute("SELECT max(version) FROM schema_version").fetchone()[0] == 1

    store = ResultsStore(path)  # migrates 1 -> 2 -> 3 -> 4 -> 5
    assert store.schema_version() == 5
    assert _table_shape(path) == _table_shape(ResultsStore(tmp_path / "fresh.duckdb").path)
    run = store.get_run(run_id)
    assert run["status"] == "done" and run["kpis"]["total_kwh"] == KPIS["total_kwh"]
    assert run["kpis"]["energy_accounting"] is None  # recorded before end-use accounting: not comparable
    assert len(store.zone_results(run_id)) == 2 and len(store.timeseries(run_id)) == 8
    assert store.get_selection("sel-1")["result"] == {"Core_ZN": "p0"}
    setting = ("office", "01-01", 31, "one-zone", "heating")
    legacy = store.ground_truth(*setting)  # kept, with an unknown digest ...
    assert sorted(legacy["value"]) == [-2.5, -1.5] and legacy["policy_digest"].isna().all()
    assert list(legacy["run_id"].isna()) == [False, True]
    assert store.has_ground_truth(*setting, {"p0": "d1"}) == set()  # ... that no digest matches
    assert store.list_ground_truth(digests={"p0": "d1"}).empty
    assert int(store.list_ground_truth()["n_values"].iloc[0]) == 2

    # new values of p0 sit beside the legacy ones; delete_run still removes the values a run produced
    store.put_ground_truth(_gt([-7.0, -8.0], policies=("p0",)))
    assert sorted(store.ground_truth(*setting, {"p0": "d1-p0"})["value"]) == [-8.0, -7.0]
    assert len(store.ground_truth(*setting)) == 4
    store.delete_run(run_id)
    assert len(store.ground_truth(*setting)) == 3
    assert ResultsStore(path).schema_version() == 5  # reopening is a no-op


def test_failed_migration_leaves_a_version_1_file_untouched(tmp_path, monkeypatch):
    path = tmp_path / "v1.duckdb"
    _make_v1_store(path)
    broken = (*store_schema.MIGRATIONS[1], "SELECT no_such_column FROM ground_truth")
    monkeypatch.setitem(store_schema.MIGRATIONS, 1, broken)
    with pytest.raises(StoreError, match="no_such_column"):
        ResultsStore(path)
    with duckdb.connect(str(path)) as con:
        assert con.execute("SELECT max(version) FROM schema_version").fetchone()[0] == 1
        columns = [
            r[0]
            for r in con.execute(
                "SELECT column_name FROM duckdb_columns() WHERE table_name = 'ground_truth'"
            ).fetchall()
        ]
        assert "policy_digest" not in columns
        assert con.execute("SELECT count(*) FROM ground_truth").fetchone()[0] == 2
        tables = {r[0] for r in con.execute("SELECT table_name FROM duckdb_tables()").fetchall()}
        assert "ground_truth_v2" not in tables
    monkeypatch.undo()
    assert ResultsStore(path).schema_version() == 5


def test_newer_schema_version_is_refused(store):
    with duckdb.connect(str(store.path)) as con:
        con.execute("INSERT INTO schema_version VALUES (99, now())")
    with pytest.raises(StoreError, match="schema version 99, newer than this bsel's 5"):
        ResultsStore(store.path)


def test_unknown_files_are_refused(tmp_path):
    path = tmp_path / "other.duckdb"
    with duckdb.connect(str(path)) as con:
        con.execute("CREATE TABLE measurements (x INTEGER)")
    with pytest.raises(StoreError, match="not a bsel results store"):
        ResultsStore(path)
    (tmp_path / "junk.duckdb").write_text("not a database")
    with pytest.raises(StoreError, match="cannot open the results store"):
        ResultsStore(tmp_path / "junk.duckdb")


def test_older_schema_is_migrated(store, monkeypatch):
    """The migration machinery with a made-up next version (6): missing steps are refused, the file untouched."""
    run_id = store.start_run("validation", "office", "default", {})
    monkeypatch.setattr(store_schema, "SCHEMA_VERSION", 7)
    monkeypatch.setattr(
        store_schema, "MIGRATIONS", {**store_schema.MIGRATIONS, 5: ("ALTER TABLE runs ADD COLUMN note VARCHAR",)}
    )
    with pytest.raises(StoreError, match="no migration from schema version 6 to 7"):
        ResultsStore(store.path)
    monkeypatch.setattr(store_schema, "SCHEMA_VERSION", 5)
    assert ResultsStore(store.path).schema_version() == 5  # the failed migration left the file untouched

    monkeypatch.setattr(store_schema, "SCHEMA_VERSION", 6)
    migrated = ResultsStore(store.path)
    assert migrated.schema_version() == 6
    assert migrated.get_run(run_id)["status"] == "running"
    with duckdb.connect(str(store.path)) as con:
        assert con.execute("SELECT note FROM runs").fetchall() == [(None,)]
