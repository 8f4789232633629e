"""Fine-tuning in the target building (real EnergyPlus, one-day episodes, real PPO, a real DuckDB file)."""

from __future__ import annotations

import dataclasses
import json
import zipfile

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from bsel.buildings import get_building
from bsel.cli import app
from bsel.policies import BatchedPPO, PolicyLibrary, PPOConfig
from bsel.policies.cloning import clone_joint_policy, clone_zone_policies, logged_steps
from bsel.policies.finetune import JOINT_CHECKPOINT, FinetuneConfig, finetune
from bsel.policies.joint import JointAgent
from bsel.policies.train import ppo_settings
from bsel.selection import SelectionConfig, select
from bsel.sim import PatchOptions, build_runner
from bsel.store import ResultsStore
from bsel.validation.controllers import AssignmentController, resolve_assignment
from tests.factories import GROUPED, SELECTION_ZONES, make_library
from tests.selection.test_two_step import build_logs

#: one-day episodes (a Tuesday: the air loops run) with one PPO update per episode
DAY = {"start": "01-03", "days": 1, "n_steps": 96, "batch_size": 32}


@pytest.fixture(scope="module")
def picked(tmp_path_factory):
    library = make_library(tmp_path_factory.mktemp("lib"), **GROUPED)
    spec = get_building("B_Denver")
    sel = select(library, build_logs(), SelectionConfig(seed=1, n_bootstrap=0), building="B_Denver")
    return spec, library, sel


@pytest.mark.slow
def test_warm_start_reproduces_the_selected_policies_then_trains_and_resumes(picked, tmp_path):
    spec, library, sel = picked
    store = ResultsStore(tmp_path / "bsel.duckdb")
    out = tmp_path / "run"
    config = FinetuneConfig(episodes=1, **DAY)
    curve = finetune(spec, sel.assignment(), library, config, out, store=store)
    assert list(curve["episode"]) == [0, 1]
    # episode 0 is the warm start before any update: the selected policies' deterministic actions (PPO's numpy
    # forward and the bank's torch forward round float32 differently: about 1e-9 relative on the energy)
    runner = build_runner(spec, PatchOptions(start=DAY["start"], days=DAY["days"]))
    idx = resolve_assignment(library, sel, runner.zones)
    plain = runner.run(AssignmentController(library, idx)).kpis
    assert curve.loc[0, "total_kwh"] == pytest.approx(plain.total_kwh, rel=1e-6)
    assert curve.loc[0, "discomfort_kh"] == pytest.approx(plain.discomfort_kh, rel=1e-6, abs=1e-9)
    assert curve.loc[1, "total_kwh"] != curve.loc[0, "total_kwh"]  # the first update changed the policies
    # the policies and the curve are saved, the evaluations are in the store
    saved = PolicyLibrary.load(out)
    assert len(saved) == len(runner.zones) and set(saved.manifest["episodes"]) == {1}
    pd.testing.assert_frame_equal(pd.read_csv(out / "curve.csv"), curve, check_dtype=False)
    assert len(store.list_runs(kind="finetune")) == 2
    # a second call with a larger budget resumes after the last saved episode
    more = finetune(spec, sel.assignment(), library, FinetuneConfig(episodes=2, **DAY), out, store=store)
    assert list(more["episode"]) == [0, 1, 2]
    pd.testing.assert_frame_equal(more.iloc[:2], curve, check_dtype=False)
    assert len(store.list_runs(kind="finetune")) == 3
    assert json.loads((out / "finetune.json").read_text())["assignment"]


@pytest.mark.parametrize("method", ["marl", "ws-ma", "sarl", "ws-sa"])
def test_every_reference_method_runs_one_episode(picked, tmp_path, method):
    spec, _library, sel = picked
    config = FinetuneConfig(episodes=1, method=method, **DAY)
    out = tmp_path / method
    curve = finetune(spec, sel.assignment(), None, config, out, logs=build_logs())
    assert list(curve["episode"]) == [0, 1] and (curve["objective_energy"] > 0).all()
    assert curve.loc[1, "total_kwh"] != curve.loc[0, "total_kwh"]  # one update changed the policies
    record = json.loads((out / "finetune.json").read_text())
    assert record["method"] == method and set(record["controlled_zones"]) == set(sel.assignment())
    assert ("cloning" in record) == method.startswith("ws-")
    assert (out / JOINT_CHECKPOINT).exists() == (method in ("sarl", "ws-sa"))


@pytest.mark.parametrize("method", ["marl", "sarl"])
@pytest.mark.slow
def test_a_curve_is_reproducible_for_a_seed(picked, tmp_path, method):
    spec, _library, sel = picked
    config = FinetuneConfig(episodes=1, method=method, seed=3, **DAY)
    a = finetune(spec, sel.assignment(), None, config, tmp_path / "a")
    b = finetune(spec, sel.assignment(), None, config, tmp_path / "b")
    columns = [c for c in a.columns if c != "seconds"]
    pd.testing.assert_frame_equal(a[columns], b[columns])
    other = finetune(spec, sel.assignment(), None, dataclasses.replace(config, seed=4), tmp_path / "c")
    assert other.loc[1, "total_kwh"] != a.loc[1, "total_kwh"]  # the seed matters
    record = json.loads((tmp_path / "a" / "finetune.json").read_text())
    assert record["config"]["seed"] == 3 and record["config"]["episodes"] == 1 and record["code_version"]


@pytest.mark.slow
def test_runs_on_ray_workers_store_their_evaluations_from_the_driver(picked, tmp_path):
    """Two seeds of MARL as Ray tasks: the same curves as in this process, every evaluation in the store."""
    _spec, library, sel = picked
    path = tmp_path / "selection.json"
    sel.fingerprint = get_building("B_Denver").fingerprint
    sel.to_json(path)
    args = ["finetune", str(path), "-b", "B_Denver", "--episodes", "1", "--start", "01-03", "--days", "1"]
    args += ["--library", str(library.directory), "--method", "marl", "--seeds", "2"]
    serial = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "a"), "--db", str(tmp_path / "a.duckdb")])
    assert serial.exit_code == 0, serial.output
    ray = CliRunner().invoke(
        app, [*args, "--out", str(tmp_path / "b"), "--db", str(tmp_path / "b.duckdb"), "--workers", "2"]
    )
    assert ray.exit_code == 0, ray.output
    for seed in (0, 1):
        a = pd.read_csv(tmp_path / "a" / f"marl_s{seed}" / "curve.csv").drop(columns="seconds")
        b = pd.read_csv(tmp_path / "b" / f"marl_s{seed}" / "curve.csv").drop(columns="seconds")
        pd.testing.assert_frame_equal(a, b)
    runs = ResultsStore(tmp_path / "b.duckdb").list_runs(kind="finetune")
    assert len(runs) == 4 and set(runs["label"]) == {"marl_s0", "marl_s1"}


def test_a_cloning_method_needs_the_logs(picked, tmp_path):
    spec, _library, sel = picked
    with pytest.raises(ValueError, match="clones the building's logs"):
        finetune(spec, sel.assignment(), None, FinetuneConfig(episodes=1, method="ws-ma", **DAY), tmp_path)


def test_the_joint_agent_resumes_after_its_last_saved_episode(picked, tmp_path):
    spec, _library, sel = picked
    out = tmp_path / "sarl"
    first = finetune(spec, sel.assignment(), None, FinetuneConfig(episodes=1, method="sarl", **DAY), out)
    more = finetune(spec, sel.assignment(), None, FinetuneConfig(episodes=2, method="sarl", **DAY), out)
    assert list(more["episode"]) == [0, 1, 2]
    pd.testing.assert_frame_equal(more.iloc[:2], first, check_dtype=False)
    # the resumed agent starts from the saved one: its episode-1 policy, evaluated again, gives episode 1's row
    agent = JointAgent(
        json.loads((out / "finetune.json").read_text())["controlled_zones"],
        ppo_settings(FinetuneConfig(**DAY)),
    )
    agent.load(out / JOINT_CHECKPOINT)  # now the episode-2 policy
    assert agent.obs_count > 2 * 96


@pytest.mark.parametrize("layout", ["per-zone", "joint"])
def test_behaviour_cloning_reproduces_the_logged_actions(layout):
    """Fitted to two days of the default controller's logs, the cloned policies set the logged minimum fraction
    within 0.05 in at least 95 % of the steps with the air loop on (mean error under 0.02)."""
    steps = logged_steps(build_logs(), SELECTION_ZONES)
    if layout == "per-zone":
        agent = BatchedPPO(len(SELECTION_ZONES), PPOConfig(seed=0), zone_names=SELECTION_ZONES)
        before = np.stack([agent.predict(s) for s in steps.states])
        fit = clone_zone_policies(agent, steps)
    else:
        agent = JointAgent(SELECTION_ZONES, ppo_settings(FinetuneConfig()), seed=0, init_action=0.9)
        before = np.stack([agent.predict(s.reshape(-1)) for s in steps.states])
        fit = clone_joint_policy(agent, steps)
    assert np.abs(before - steps.actions)[steps.active].mean() > 0.1  # an untrained policy does not match
    assert fit.n_steps == int(steps.active.sum()) > 100
    assert fit.within_tolerance >= 0.95 and fit.mae < 0.02, fit


@pytest.mark.slow
def test_finetune_command_then_export(picked, tmp_path):
    _spec, library, sel = picked
    path = tmp_path / "selection.json"
    sel.fingerprint = get_building("B_Denver").fingerprint
    sel.to_json(path)
    cli = CliRunner()
    args = ["finetune", str(path), "-b", "B_Denver", "--episodes", "1", "--start", "01-03", "--days", "1"]
    args += ["--out", str(tmp_path / "ft"), "--db", str(tmp_path / "bsel.duckdb"), "--library", str(library.directory)]
    refused = cli.invoke(app, [*args, "--method", "marl", "--gamma", "1.5"])
    assert refused.exit_code == 2 and "gamma=1.5" in refused.output
    result = cli.invoke(app, [*args, "--method", "transfer", "--method", "marl", "--gamma", "0.5"])
    assert result.exit_code == 0, result.output
    assert "transfer seed 0" in result.output and "marl seed 0" in result.output
    assert json.loads((tmp_path / "ft" / "marl_s0" / "finetune.json").read_text())["config"]["gamma"] == 0.5
    # the curves side by side against the flat lines of the same period and objective
    base = cli.invoke(
        app, ["baseline", "-b", "B_Denver", "--start", "01-03", "--days", "1", "--fractions", "0.3,0.6", "--json"]
    )
    assert base.exit_code == 0, base.output
    (tmp_path / "baseline.json").write_text(base.output)
    report = cli.invoke(app, ["finetune-report", str(tmp_path / "ft"), "--baseline", str(tmp_path / "baseline.json")])
    assert report.exit_code == 0, report.output
    baseline = json.loads(base.output.splitlines()[-1])
    default_cost = baseline["default"]["objective_energy"] + 20 * baseline["default"]["discomfort_total_kh"]
    assert f"default controller {default_cost:,.1f}" in report.output
    for method in ("transfer", "marl"):
        curve = pd.read_csv(tmp_path / "ft" / f"{method}_s0" / "curve.csv")
        row = next(line for line in report.output.splitlines() if line.startswith(f"| {method} "))
        assert f"{-curve['objective_value'].iloc[0]:,.1f}" in row  # episode 0's cost, as the curve has it
    other = json.loads(base.output.splitlines()[-1]) | {"start": "01-04"}
    (tmp_path / "other.json").write_text(json.dumps(other))
    refused = cli.invoke(app, ["finetune-report", str(tmp_path / "ft"), "--baseline", str(tmp_path / "other.json")])
    assert refused.exit_code == 2 and "1 days from 01-03" in refused.output
    run = tmp_path / "ft" / "transfer_s0"
    exported = cli.invoke(
        app,
        [
            "export",
            str(run / "selection.json"),
            "--library",
            str(run),
            "--unvalidated",
            "--out",
            str(tmp_path / "p.zip"),
        ],
    )
    assert exported.exit_code == 0, exported.output
    with zipfile.ZipFile(tmp_path / "p.zip") as zf:
        manifest = json.loads(zf.read("manifest.json"))
    assert set(manifest["zones"]) == set(sel.zones)
    assert all(z["policy_id"].startswith("finetuned/") for z in manifest["zones"].values())


def test_training_for_the_site_objective_sees_the_zone_shares():
    """The runner computes the per-step zone shares only for controllers that ask: training for `site` asks, and
    the shares it receives add up to the building's metered energy of each step."""
    from bsel.policies.train import TrainingController

    class Recorder:
        needs_zone_energy = True

        def __init__(self):
            self.totals = []

        def __call__(self, states, info):
            self.totals.append(float(info.zone_energy.sum()))
            return info.default_action

    assert TrainingController(None, "site").needs_zone_energy
    assert not TrainingController(None, "heating").needs_zone_energy
    runner = build_runner(get_building("B_Denver"), PatchOptions(start="01-03", days=1))
    rec = Recorder()
    result = runner.run(rec)
    shares = result.records.groupby("timestamp")[
        [c for c in result.records if c.endswith("_kwh") and c.startswith("zone_")]
    ]
    per_step = shares.sum().sum(axis=1).to_numpy()
    assert rec.totals[0] == 0.0 and sum(rec.totals) > 0
    assert rec.totals[1:] == pytest.approx(per_step[:-1].tolist(), rel=1e-9, abs=1e-9)  # step k sees step k-1
