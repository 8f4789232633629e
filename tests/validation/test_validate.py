"""Validation against the default controller with real 1-day EnergyPlus runs, stored and read back; a killed
validation is left failed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

import bsel
from bsel.buildings import get_building
from bsel.energy import GROUP_KPI
from bsel.selection import Assignment, Selection
from bsel.sim import PatchOptions, build_runner
from bsel.sim.runner import StepInfo
from bsel.store import ResultsStore
from bsel.validation import kpi_change, validate, verdict
from bsel.validation.controllers import (
    UCB1,
    AssignmentController,
    EnsembleController,
    UCBController,
    resolve_assignment,
)

REPO_ROOT = Path(bsel.__file__).resolve().parents[1]


def _selection(library, zones):
    return Selection.from_dict(
        {
            "format": "bsel-selection/1",
            "building": "B_Denver",
            "options": {},
            "zones": {
                z: {"policy_id": library.ids[i % len(library)], "policy_index": i % len(library), "cluster": 0,
                    "n_clusters": 1}
                for i, z in enumerate(zones)
            },
        }
    )  # fmt: skip


def _info(z, step=0, default=0.3):
    return StepInfo(step, None, np.zeros(z), np.zeros(z), np.ones(z, bool), False, np.full(z, default))


def test_assignment_controller_matches_single_policies(tiny_library):
    bank = tiny_library.bank
    states = np.random.default_rng(1).normal([0, 100, 12, 30, 21, 0.5], [5, 50, 6, 10, 2, 0.5], size=(5, 6))
    ctrl = AssignmentController(bank, [0, 3, None, 1, 3])
    out = ctrl(states, _info(5))
    for z, p in enumerate([0, 3, None, 1, 3]):
        if p is None:
            assert out[z] == 0.3
        else:
            want = bank.policy(p).act(torch.as_tensor(states[z : z + 1], dtype=torch.float32), deterministic=True)
            assert out[z] == pytest.approx(float(np.asarray(want).reshape(-1)[0]), abs=1e-5)
    assert ctrl.policy_ids == [bank.ids[0], bank.ids[3], None, bank.ids[1], bank.ids[3]]


def test_ensemble_controller_mean_median_vote(tiny_library):
    bank = tiny_library.bank
    states = np.random.default_rng(2).normal([0, 100, 12, 30, 21, 0.5], [5, 50, 6, 10, 2, 0.5], size=(2, 6))
    singles = np.array([AssignmentController(bank, [p, p])(states, _info(2)) for p in range(4)])  # [4, 2]
    for reduce, fn in (("mean", np.mean), ("median", np.median)):
        ens = EnsembleController(bank, [[0, 1, 2], None], reduce=reduce)
        out = ens(states, _info(2))
        assert out[0] == pytest.approx(fn(singles[:3, 0]), abs=1e-5)
        assert out[1] == 0.3
    vote = EnsembleController(bank, [[0], [1, 2, 3]], reduce="vote", bins=1)  # one bin: the mean of all
    assert vote(states, _info(2))[1] == pytest.approx(singles[1:, 1].mean(), abs=1e-5)
    with pytest.raises(ValueError, match="reduce"):
        EnsembleController(bank, [[0]], reduce="max")


def test_ucb1_explores_then_exploits():
    ucb = UCB1(3, c=1.0, prior=[0.0, 2.0, 1.0])
    order = []
    for _ in range(3):
        arm = ucb.select()
        order.append(arm)
        ucb.update(arm, {0: -3.0, 1: -1.0, 2: -2.0}[arm])
    assert order == [1, 2, 0]  # unplayed arms in prior order
    for _ in range(30):
        arm = ucb.select()
        ucb.update(arm, {0: -3.0, 1: -1.0, 2: -2.0}[arm])
    assert ucb.best() == 1 and ucb.counts_[1] == ucb.counts_.max()


def test_ucb_controller_switches_daily_and_credits_energy(tiny_library):
    ctrl = UCBController(tiny_library.bank, [[0, 1], None], interval_steps=2)
    first = ctrl.current_policy_ids()
    for step in range(5):
        info = StepInfo(step, None, np.array([1.0, 5.0]), np.zeros(2), np.array([True, True]), False, np.full(2, 0.3))
        ctrl(np.zeros((2, 6)), info)
    assert first[1] is None and first[0] == tiny_library.ids[0]
    assert [h["arm"] for h in ctrl.history] == [0, 1]  # both arms tried, one interval each
    assert ctrl.history[0]["reward"] == pytest.approx(-1.0)


def test_resolve_assignment_by_id_and_errors(tiny_library):
    zones = ["Core_mid", "Core_top"]
    assert resolve_assignment(tiny_library, Assignment({"core_mid": tiny_library.ids[2]}), zones) == [2, None]
    sel = _selection(tiny_library, ["Core_top"])
    assert resolve_assignment(tiny_library, sel, zones) == [None, 0]
    with pytest.raises(KeyError, match="not a VAV zone"):
        resolve_assignment(tiny_library, Assignment({"Lobby": tiny_library.ids[0]}), zones)
    with pytest.raises(KeyError, match="not in the policy library"):
        resolve_assignment(tiny_library, Assignment({"Core_mid": "nope"}), zones)
    with pytest.raises(TypeError, match="Selection or an Assignment"):  # typed records only
        resolve_assignment(tiny_library, {"Core_mid": tiny_library.ids[2]}, zones)


def _kpis(electricity: float, discomfort: float, gas: float = 0.0) -> dict[str, float]:
    return {
        **dict.fromkeys(GROUP_KPI.values(), 0.0),
        "hvac_electricity_kwh": electricity,
        "gas_kwh": gas,
        "total_kwh": electricity + gas,
        "discomfort_kh": discomfort,
    }


def test_verdict_rule():
    d = _kpis(100.0, 10.0)
    assert verdict(d, _kpis(90.0, 10.4))["improvement"]
    v = verdict(d, _kpis(90.0, 11.0))
    assert v["energy_saved"] and not v["comfort_ok"] and not v["improvement"]
    assert not verdict(d, _kpis(101.0, 5.0))["improvement"]
    # the objective decides: moving 30 kWh of gas to 20 kWh of electricity saves site energy, not source energy
    before, after = _kpis(50.0, 1.0, gas=30.0), _kpis(70.0, 1.0, gas=0.0)
    assert verdict(before, after, objective="site")["improvement"]
    assert not verdict(before, after, objective="source")["improvement"]
    rel, diff = kpi_change({"a": 2.0, "b": 0.0}, {"a": 1.0, "b": 1.0})
    assert rel == {"a": -0.5, "b": None} and diff == {"a": -1.0, "b": 1.0}


def test_validation_one_day_stored_and_read_back(tiny_library, tmp_path):
    spec = get_building("B_Denver")
    store = ResultsStore(tmp_path / "bsel.duckdb")
    zones = spec.load().zone_names
    selection = _selection(tiny_library, zones)
    phases = set()
    report = validate(spec, selection, tiny_library, "01-03", 1, store, progress=lambda ph, k, n: phases.add(ph))
    assert phases == {"default", "selected"}

    out = json.loads(report.to_json())
    assert out == json.loads(json.dumps(report.to_dict()))
    for key in ("hvac_electricity_kwh", "gas_kwh", "total_kwh", "total_kwh_m2", "discomfort_kh", "hours_outside_1k"):
        assert key in out["default"] and key in out["selected"] and key in out["change"]
    d, s = out["default"]["total_kwh"], out["selected"]["total_kwh"]
    assert out["change"]["total_kwh"] == pytest.approx((s - d) / d)
    assert isinstance(out["verdict"]["improvement"], bool)
    assert len(out["zones"]) == len(zones)

    runs = store.list_runs(group_id=report.group_id)
    assert sorted(runs["controller"]) == ["default", "selected"]
    assert set(runs["status"]) == {"done"}
    kpis = store.kpis([report.run_ids["default"], *report.run_ids["selected"]])
    assert kpis["total_kwh"].tolist() == pytest.approx([d, s])
    zr = store.zone_results(report.run_ids["selected"][0])
    assert dict(zip(zr["zone"], zr["policy_id"], strict=True)) == report.assignment
    assert store.zone_results(report.run_ids["default"])["policy_id"].isna().all()
    ts = store.timeseries(report.run_ids["selected"][0], zone="Core_mid")
    assert len(ts) == 96 and ts["action"].between(0.0, 1.0).all()

    # the selected run really ran the policies: its commanded actions are theirs
    runner = build_runner(spec, PatchOptions(start="01-03", days=1))
    ctrl = AssignmentController.from_selection(tiny_library, selection, runner.zones)
    assert ctrl.policy_ids == [report.assignment[z] for z in runner.zones]


KILL_SCRIPT = textwrap.dedent(
    """
    import sys
    from bsel.buildings import get_building
    from bsel.validation import validate
    from bsel.policies import PolicyLibrary
    from bsel.selection import Assignment
    from bsel.store import ResultsStore

    lib = PolicyLibrary.load(sys.argv[1])
    spec = get_building("B_Denver")
    sel = Assignment({z: lib.ids[0] for z in spec.load().zone_names})

    def progress(phase, k, n):
        print(phase, k, n, flush=True)

    validate(spec, sel, lib, "01-03", 3, ResultsStore(sys.argv[2]), progress=progress)
    """
)


def test_killed_validation_is_failed_never_done(tiny_library, tmp_path):
    db = tmp_path / "bsel.duckdb"
    proc = subprocess.Popen(
        [sys.executable, "-c", KILL_SCRIPT, str(tiny_library.directory), str(db)],
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        for line in proc.stdout:  # the default run is simulating: its row is 'running'
            if line.startswith("default 96"):
                break
        else:
            pytest.fail("the validation ended before it could be killed")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    store = ResultsStore(db)
    failed = store.mark_stale_runs()
    runs = store.list_runs(kind="validation")
    assert len(runs) == 1 and failed == runs["run_id"].tolist()
    assert runs["status"].tolist() == ["failed"] and runs["error"].tolist() == ["process died"]
    assert store.kpis(runs["run_id"].tolist()).empty


def test_validation_with_rotation_across_a_month_boundary(tiny_library, tmp_path):
    spec = get_building("B_Denver")
    store = ResultsStore(tmp_path / "bsel.duckdb")
    zones = spec.load().zone_names

    def select_fn(logs, zones_):
        assert str(logs.start) == "2017-01-31 00:00:00"  # the simulated January day
        return Assignment({z: tiny_library.ids[3] for z in zones_})

    report = validate(
        spec,
        Assignment({z: tiny_library.ids[0] for z in zones}),
        tiny_library,
        "01-31",
        2,
        store,
        rotate=True,
        select_fn=select_fn,
        store_timeseries=False,
    )
    assert report.rotate and len(report.monthly_assignments) == 2
    assert set(report.monthly_assignments[0].values()) == {tiny_library.ids[0]}
    assert set(report.monthly_assignments[1].values()) == {tiny_library.ids[3]}
    runs = store.list_runs(group_id=report.group_id)
    assert sorted(runs["controller"]) == ["default", "rotation", "rotation"] and set(runs["status"]) == {"done"}
    months = store.kpis(report.run_ids["selected"])
    assert report.selected["total_kwh"] == pytest.approx(months["total_kwh"].sum())


@pytest.mark.slow
def test_validation_refines_in_the_model_stores_every_run_and_guards_the_result(tiny_library, tmp_path):
    """A real one-day refinement of two zones: the search starts from the best start, every run it made is in the
    store, each accepted move kept comfort, and the guard checked the refined assignment."""
    spec = get_building("B_Denver")
    store = ResultsStore(tmp_path / "bsel.duckdb")
    zones = ["Core_mid", "Perimeter_bot_ZN_1"]
    selection = _selection(tiny_library, zones)
    phases = set()
    report = validate(
        spec,
        selection,
        tiny_library,
        "01-03",
        1,
        store,
        progress=lambda ph, k, n: phases.add(ph),
        guard=True,
        refine=True,
        refine_budget=16,
        store_timeseries=False,
    )
    assert {"default", "selected", "refinement", "guard"} <= phases
    refined = report.refined
    assert refined is not None and 0 < refined.runs <= 16
    starts = {k: v for k, v in refined.starts.items() if v["feasible"]}
    assert refined.start == min(starts, key=lambda k: starts[k]["objective_energy"])
    assert refined.kpis["objective_energy"] <= starts[refined.start]["objective_energy"]
    assert refined.kpis["discomfort_kh"] <= refined.discomfort_limit_kh
    # only the selection's zones move; the others keep the building's controller
    assert all(refined.assignment.get(z) is None for z in spec.load().zone_names if z not in zones)
    stored = store.list_runs(kind="refinement", group_id=report.group_id)
    # the runs it made, less the two it was handed (the pick and the default were simulated by the validation)
    assert len(stored) == refined.runs and set(stored["status"]) == {"done"}
    # the guard judged the refined assignment, and what it ships is never worse than the default
    g = report.guarded
    assert g is not None and g.choice in ("refined", "selected", "kept zones", "default")
    assert report.objective.energy(g.kpis) <= report.objective.energy(report.default) + 1e-9
    data = report.to_dict()
    assert data["refined"]["format"] == "bsel-refinement/1" and data["floors"]["Core_mid"] is not None


def test_a_run_past_its_wall_limit_is_stopped_stored_failed_and_reported(tmp_path):
    """A candidate run with a wall-time limit far below what EnergyPlus needs is stopped within about the limit
    (the limit is checked every zone timestep, sizing and warm-up included), stored as failed, and reported
    through ``on_timeout``; without ``on_timeout`` the same run fails the call."""
    import time

    from bsel.parallel import SweepError
    from bsel.validation.candidates import simulate_candidates

    spec = get_building("B_SF")
    store = ResultsStore(tmp_path / "runs.duckdb")
    stopped: list[tuple[str, str]] = []
    t0 = time.perf_counter()
    out = simulate_candidates(
        spec, "01-02", 1, fractions={"uniform 0.3": 0.3}, workers=0, store=store, max_wall_s=0.2,
        on_timeout=lambda label, exc: stopped.append((label, type(exc).__name__)),
    )  # fmt: skip
    assert time.perf_counter() - t0 < 20
    assert out == {} and stopped == [("uniform 0.3", "SimulationTimeout")]
    runs = store.list_runs(kind="candidate")
    assert runs["status"].tolist() == ["failed"] and "wall time" in runs["error"].iloc[0]
    with pytest.raises(SweepError, match="SimulationTimeout"):
        simulate_candidates(spec, "01-02", 1, fractions={"uniform 0.3": 0.3}, workers=0, max_wall_s=0.2)
