"""A tiny real training run end to end: EnergyPlus episodes of 1 day, PPO with a few hundred steps."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch
from safetensors.numpy import load_file

from bsel.policies import PolicyLibrary
from bsel.policies.train import RunSpec, TrainConfig, plan_runs, train_library, train_run

TINY = dict(
    start="01-10",
    days=1,
    episodes=2,
    variants=("base",),
    weights=(0.0, 1.0),
    seeds=(0,),
    workers=1,
    n_steps=48,
    batch_size=24,
    n_epochs=2,
)


def test_plan_puts_reference_runs_first():
    runs = plan_runs(TrainConfig(variants=("base", "blinds"), weights=(0.0, 0.1, 1.0), seeds=(0, 1)))
    assert len(runs) == 12
    first_positive = next(i for i, r in enumerate(runs) if r.weight > 0)
    assert all(r.weight == 0 for r in runs[:first_positive]) and first_positive == 4
    assert RunSpec("blinds", 1.0, 1).reference_id == "blinds_w0_s1"


def test_init_actions_follow_the_seed_position():
    config = TrainConfig(variants=("base",), weights=(0.0, 1.0), seeds=(3, 4, 5), init_actions=(0.101, 0.3))
    starts = {(r.weight, r.seed): r.init_action for r in plan_runs(config)}
    assert starts == {(0.0, 3): 0.101, (0.0, 4): 0.3, (0.0, 5): 0.101, (1.0, 3): 0.101, (1.0, 4): 0.3, (1.0, 5): 0.101}
    assert {r.init_action for r in plan_runs(TrainConfig(variants=("base",), init_action=0.2))} == {0.2}
    with pytest.raises(ValueError, match="strictly between 0.1 and 1.0"):
        TrainConfig(init_actions=(0.1,))


@pytest.mark.slow
def test_tiny_library_end_to_end_and_resume(tmp_path):
    config = TrainConfig(library_dir=str(tmp_path / "lib"), **TINY)
    summaries = train_library(config, show_progress=False)
    assert {s["run_id"] for s in summaries} == {"base_w0_s0", "base_w1_s0"}
    library = PolicyLibrary.load(tmp_path / "lib")
    assert len(library) == 30
    m = library.manifest
    assert set(m["diversity_weight"]) == {0.0, 1.0}
    assert m["source_hvac_kwh"].notna().all() and m["default_hvac_kwh"].gt(0).all()
    assert (tmp_path / "lib" / "curves" / "base_w1_s0.csv").exists()
    # the w > 0 run saw its reference: a non-zero diversity term in its updates
    import json

    updates = json.loads((tmp_path / "lib" / "curves" / "base_w1_s0.updates.json").read_text())
    assert updates and np.nanmean([np.nanmean(u["diversity"]) for u in updates]) > 0
    # resuming trains nothing new and keeps the finished runs
    assert train_library(config, show_progress=False) == []
    assert len(PolicyLibrary.load(tmp_path / "lib")) == 30
    # the report of that library: sections, tables and plots from the files in the folder
    from bsel.policies.report import _run_table
    from bsel.workflows.library import library_report

    report = library_report(tmp_path / "lib", n_states=20).read_text()
    for part in ("## Learning curves", "## Energy of the w = 0 policies", "## Spread of policy behaviour against w"):
        assert part in report
    assert "policy_std" in report and "spread grows with w at every step: " in report
    assert "- action map: sigmoid (" in report
    assert "w = 0 runs using less HVAC electricity than the default: " in report
    assert (tmp_path / "lib" / "learning_curves.png").stat().st_size > 1000
    assert (tmp_path / "lib" / "behaviour_spread.png").stat().st_size > 1000
    # the training settings, read from library.json, each with its reason
    from bsel.policies.report import setting_reasons, training_settings

    settings = training_settings(json.loads((tmp_path / "lib" / "library.json").read_text())).set_index("setting")
    assert list(settings.index) == list(setting_reasons()) and settings["why"].str.len().min() > 20
    assert settings.loc["learning_rate", "values"] == f"{config.learning_rate:g}"
    assert settings.loc["n_steps, batch_size, n_epochs", "values"] == (
        f"{config.n_steps} / {config.batch_size} / {config.n_epochs}"
    )
    assert settings.loc["episodes", "values"] == str(config.episodes)
    assert "## Training settings, and why" in report and "| learning_rate | " in report
    # with the source building's simple references in the folder, each w = 0 run is held against them
    from bsel.buildings import get_building
    from bsel.policies.report import against_references
    from bsel.validation.baseline import fixed_fraction_baseline

    baseline = fixed_fraction_baseline(get_building("A"), "01-10", 1, fractions=(0.1, 0.5), workers=1)
    (tmp_path / "lib" / "baseline.json").write_text(json.dumps(baseline.to_dict()))
    report = library_report(tmp_path / "lib", n_states=20).read_text()
    assert "## The w = 0 policies against the simple references" in report
    w0 = m[m["diversity_weight"] == 0].iloc[0]
    table = against_references(_run_table(m, json.loads((tmp_path / "lib" / "library.json").read_text())), baseline)
    assert list(table["run_id"]) == ["base_w0_s0"] and table["init_action"].iloc[0] == 0.3
    assert table["total_kwh"].iloc[0] == w0["source_total_kwh"]
    default_energy = baseline.default["objective_energy"]
    assert abs(default_energy - w0["default_total_kwh"]) < 1e-6 * default_energy  # the same default run
    best = baseline.fixed[baseline.best]["objective_energy"] if baseline.best is not None else default_energy
    assert table["vs_best_fixed_pct"].iloc[0] == pytest.approx(100 * (w0["source_total_kwh"] / best - 1))
    assert table["vs_best_fixed_kwh"].iloc[0] == pytest.approx(w0["source_total_kwh"] - best)
    meets = bool(w0["source_total_kwh"] <= best and w0["source_mean_discomfort_kh"] <= w0["default_mean_discomfort_kh"])
    assert table["meets_best_fixed"].iloc[0] == meets
    assert f"at or below the default's: {int(meets)} of 1; nearest: " in report
    assert f"({table['vs_best_fixed_kwh'].iloc[0]:+.1f} kWh) from it." in report
    # the action range: per w, the spread over policies of their mean action, which matches a direct computation
    from bsel.policies.report import action_range

    assert "## Range of the actions, per diversity weight" in report
    lib = PolicyLibrary.load(tmp_path / "lib")
    table = action_range(lib).set_index("diversity_weight")
    assert table["n_policies"].sum() == len(lib)
    import torch

    i = int(np.flatnonzero(lib.manifest["diversity_weight"].to_numpy() == 0.0)[0])
    with torch.no_grad():
        own = float(lib.bank.subset([i]).deterministic_action(torch.as_tensor(lib.visited_states(i))).mean())
    assert table.loc[0.0, "min"] <= own <= table.loc[0.0, "max"]
    assert (table["min"] <= table["median"]).all() and (table["median"] <= table["max"]).all()
    assert ((table["min"] >= 0.1) & (table["max"] <= 1.0)).all()


def test_same_seed_gives_the_same_weights(tmp_path):
    config = TrainConfig(**{**TINY, "episodes": 1})
    run = RunSpec("base", 0.0, 0)
    weights = []
    for name in ("a", "b"):
        train_run(dataclasses.replace(config, library_dir=str(tmp_path / name)), run)
        weights.append(load_file(str(tmp_path / name / "weights" / "base_w0_s0.safetensors")))
    assert weights[0].keys() == weights[1].keys()
    for key in weights[0]:
        np.testing.assert_array_equal(weights[0][key], weights[1][key], err_msg=key)


@pytest.mark.slow
def test_runs_as_ray_tasks_give_the_same_library_and_resume(tmp_path):
    """Two seeds of w = 0 on a local Ray of 2 workers: the same weights as one after another in this process;
    a second call trains nothing."""
    config = TrainConfig(**{**TINY, "episodes": 1, "weights": (0.0,), "seeds": (0, 1)})
    serial = dataclasses.replace(config, library_dir=str(tmp_path / "serial"), workers=1)
    on_ray = dataclasses.replace(config, library_dir=str(tmp_path / "ray"), workers=2)
    assert len(train_library(serial, show_progress=False)) == 2
    assert len(train_library(on_ray, show_progress=False)) == 2
    for run_id in ("base_w0_s0", "base_w0_s1"):
        a = load_file(str(tmp_path / "serial" / "weights" / f"{run_id}.safetensors"))
        b = load_file(str(tmp_path / "ray" / "weights" / f"{run_id}.safetensors"))
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{run_id} {key}")
    assert train_library(on_ray, show_progress=False) == []
    assert len(PolicyLibrary.load(tmp_path / "ray")) == len(PolicyLibrary.load(tmp_path / "serial")) > 0
    # every run records the command that trained the library, not the command line of the worker that ran it
    from bsel.provenance import command_line

    runs = PolicyLibrary.load(tmp_path / "ray").info["runs"]
    assert {r["command"] for r in runs.values()} == {command_line()}


@pytest.mark.slow
def test_extend_trains_a_finished_run_on_from_its_saved_policies(tmp_path):
    lib = tmp_path / "lib"
    config = TrainConfig(library_dir=str(lib), **TINY)
    train_library(config, show_progress=False)
    before = PolicyLibrary.load(lib)
    w1_before = load_file(str(lib / "weights" / "base_w1_s0.safetensors"))
    w0_before = load_file(str(lib / "weights" / "base_w0_s0.safetensors"))
    # without --extend more episodes change nothing; with it only the asked-for weight is trained on
    longer = dataclasses.replace(config, episodes=3)
    assert train_library(longer, show_progress=False) == []
    summaries = train_library(dataclasses.replace(longer, extend=True, weights=(1.0,)), show_progress=False)
    assert [s["run_id"] for s in summaries] == ["base_w1_s0"]
    after = PolicyLibrary.load(lib)
    m = after.manifest.set_index("policy_id")
    assert set(m.loc[m["run_id"] == "base_w1_s0", "episodes"]) == {3}
    assert set(m.loc[m["run_id"] == "base_w0_s0", "episodes"]) == {2}
    assert after.ids == before.ids
    w1_after = load_file(str(lib / "weights" / "base_w1_s0.safetensors"))
    assert not np.array_equal(w1_after["actor_w1"], w1_before["actor_w1"])  # trained on
    w0_after = load_file(str(lib / "weights" / "base_w0_s0.safetensors"))
    for key in w0_before:
        np.testing.assert_array_equal(w0_after[key], w0_before[key], err_msg=key)
    curve = pd.read_csv(lib / "curves" / "base_w1_s0.csv")
    assert sorted(curve["episode"].unique()) == [1, 2, 3] and len(curve) == 3 * 15
    info = after.info["runs"]["base_w1_s0"]
    assert info["config"]["continued_from"]["episodes"] == 2
    assert info["config"]["train"]["episodes"] == 3
    assert after.visited_states(after.filter(run_id="base_w1_s0")).shape[0] == 15


def test_unknown_variant_is_refused():
    with pytest.raises(ValueError, match="unknown variants"):
        TrainConfig(variants=("sunny",))


def test_bad_settings_are_refused_with_the_field_named():
    with pytest.raises(ValueError, match="gamma=1.5"):
        TrainConfig(gamma=1.5)
    with pytest.raises(ValueError, match="credit must be"):
        TrainConfig(credit="team")
    with pytest.raises(ValueError, match="start_margin must be a finite number >= 0"):
        TrainConfig(action_map="clip", start_margin=-0.5)
    with pytest.raises(ValueError, match="start_margin=1.0 needs action_map='clip'"):
        TrainConfig(start_margin=1.0)
    assert TrainConfig(action_map="clip", init_actions=(0.1,), start_margin=2.0).start_margin == 2.0


def test_library_train_command_starts_past_the_bound_and_records_it(tmp_path):
    """`bsel library train --start-margin`: refused without the clip map (field named); with it a real one-day run
    starts on the bound with its mean past it, and library.json records the margin."""
    import json

    from typer.testing import CliRunner

    from bsel.cli import app

    cli = CliRunner()
    lib = tmp_path / "lib"
    args = ["library", "train", "--episodes", "1", "--seeds", "1", "--variants", "base", "--weights", "0"]
    args += ["--workers", "1", "--start", "01-10", "--days", "1", "--n-steps", "48", "--batch-size", "24"]
    args += ["--library", str(lib), "--start-margin", "2"]
    refused = cli.invoke(app, [*args, "--init-actions", "0.3"])  # the thesis's sigmoid map
    assert refused.exit_code == 2 and "start_margin=2.0 needs action_map='clip'" in refused.output
    result = cli.invoke(app, [*args, "--init-actions", "0.1", "--action-map", "clip", "--objective", "site"])
    assert result.exit_code == 0, result.output
    info = json.loads((lib / "library.json").read_text())["runs"]["base_w0_s0"]["config"]
    assert info["train"]["start_margin"] == 2.0 and info["run"]["init_action"] == 0.1
    library = PolicyLibrary.load(lib)
    idx = library.filter(run_id="base_w0_s0")
    states = torch.as_tensor(library.visited_states(idx), dtype=torch.float32)  # [15, K, 6]
    actions = library.bank.subset(list(idx)).deterministic_action(states.reshape(-1, 6)).numpy()
    # after a day of training every zone still acts on the bound in every visited state (with the mean on the bound
    # the near-zero output weights put about half of the states above it)
    assert actions.size > 15 * 20 and (actions == 0.1).all()
