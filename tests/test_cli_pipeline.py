"""The selection pipeline through the command line: rank -> select -> export -> validate (real OPE, real
EnergyPlus for 1 day, a real DuckDB file), on a small library and a slice of the bundled sample logs."""

from __future__ import annotations

import json
import zipfile

import pytest
from typer.testing import CliRunner

from bsel.cli import app
from bsel.store import ResultsStore
from tests.factories import GROUPED, make_library
from tests.selection.test_two_step import build_logs

runner = CliRunner()


@pytest.mark.slow
def test_rank_select_export_validate(tmp_path):
    make_library(tmp_path / "lib", **GROUPED)
    logs = tmp_path / "logs.csv"
    build_logs().to_csv(logs)
    lib = ["--library", str(tmp_path / "lib")]

    ranked = runner.invoke(
        app, ["rank", str(logs), "-b", "B_Denver", "--method", "snipw", "--out", str(tmp_path / "rank.csv"), *lib]
    )
    assert ranked.exit_code == 0, ranked.output
    assert "Core_mid" in ranked.output and (tmp_path / "rank.csv").exists()

    sel_path = tmp_path / "selection.json"
    selected = runner.invoke(
        app,
        [
            "select",
            str(logs),
            "-b",
            "B_Denver",
            "--step3",
            "gk",
            "--step5",
            "snip",
            "--k",
            "3",
            "--seed",
            "1",
            "--out",
            str(sel_path),
            *lib,
        ],
    )
    assert selected.exit_code == 0, selected.output
    selection = json.loads(sel_path.read_text())
    assert selection["format"] == "bsel-selection/1"
    assert set(selection["zones"]) == {"Core_mid", "Perimeter_bot_ZN_1"}
    assert selection["options"]["step3_method"] == "gk" and selection["options"]["seed"] == 1

    out_zip = tmp_path / "policies.zip"
    exported = runner.invoke(app, ["export", str(sel_path), "--out", str(out_zip), *lib])
    assert exported.exit_code == 2 and "has not been validated" in exported.output
    exported = runner.invoke(app, ["export", str(sel_path), "--out", str(out_zip), "--unvalidated", *lib])
    assert exported.exit_code == 0, exported.output
    with zipfile.ZipFile(out_zip) as zf:
        manifest = json.loads(zf.read("manifest.json"))
    assert set(manifest["zones"]) == {"Core_mid", "Perimeter_bot_ZN_1"}

    db = tmp_path / "bsel.duckdb"
    validated = runner.invoke(
        app,
        [
            "validate",
            "--selection",
            str(sel_path),
            "-b",
            "B_Denver",
            "--start",
            "01-16",
            "--days",
            "1",
            "--db",
            str(db),
            "--baseline",
            "--refine-budget",
            "14",
            "--json",
            "--out",
            str(tmp_path / "validation.json"),
            *lib,
        ],
    )
    assert validated.exit_code == 0, validated.output
    assert "reference:" in validated.output and "refinement (" in validated.output
    report = json.loads(validated.output.strip().splitlines()[-1])
    assert len(report["baseline"]["fixed"]) == 10
    refined = report["refined"]
    assert 0 < refined["runs"] <= 14 and refined["budget"] == 14
    # the guard checked the refined assignment: with the budget spent before convergence it simulated it
    moved = [z for z, p in refined["assignment"].items() if p is not None]
    assert refined["converged"] or not moved or report["guarded"]["runs"] >= len(moved)
    assert report["guarded"]["choice"] in ("refined", "selected", "kept zones", "default")
    assert len(ResultsStore(db).list_runs(kind="refinement")) == refined["runs"]
    # the hint to anchor appears exactly when the best fixed fraction needs less than what the guard ships
    best = report["baseline"]["best"]
    beaten = best is not None and best["objective_energy"] < report["guarded"]["kpis"]["objective_energy"]
    assert ("hint: A fixed fraction of" in validated.output) == beaten
    if beaten:
        assert f"--anchor {best['fraction']:g})" in validated.output
    for side in ("default", "selected"):
        assert report[side]["hvac_electricity_kwh"] > 0 and "discomfort_kh" in report[side]
    runs = ResultsStore(db).list_runs(kind="validation")
    shipped = {z: p for z, p in report["guarded"]["assignment"].items() if p is not None}
    own_run = bool(shipped) and shipped != {z: p for z, p in report["assignment"].items() if p is not None}
    # the default, the pick and, when the guard ships an assignment of its own, its run with the time series
    assert sorted(runs["controller"]) == sorted(["default", "selected", *(["guarded"] * own_run)])
    assert set(runs["status"]) == {"done"} and (report["run_ids"].get("guarded") is not None) == own_run

    # the guarded assignment of that validation, simulated over another day without a new guard
    again = ["validate", "--selection", str(sel_path), "-b", "B_Denver", "--start", "01-17", "--days", "1"]
    again += ["--db", str(db), "--no-guard", "--json", *lib]
    checked = runner.invoke(app, [*again, "--validation", str(tmp_path / "validation.json")])
    assert checked.exit_code == 0, checked.output
    second = json.loads(checked.output.strip().splitlines()[-1])
    assert second["assignment"] == report["guarded"]["assignment"] and second["start"] == "01-17"
    assert "guarded" not in second or not second["guarded"]
    assert second["refined"] is None  # a check of an assignment as it is: no refinement
    bad = tmp_path / "not_a_report.json"
    bad.write_text(json.dumps({"format": "bsel-selection/1"}))
    refused = runner.invoke(app, [*again, "--validation", str(bad)])
    assert refused.exit_code == 2 and "field 'format' must be 'bsel-validation/1'" in refused.output
    assert "not_a_report.json" in refused.output and "Traceback" not in refused.output


def test_select_with_bad_logs_fails_cleanly(tmp_path):
    make_library(tmp_path / "lib", **GROUPED)
    bad = tmp_path / "bad.csv"
    bad.write_text("timestamp;zone;action\n2017-01-01 00:00;Core_mid;0.3\n")
    result = runner.invoke(app, ["select", str(bad), "-b", "B_Denver", "--library", str(tmp_path / "lib")])
    assert result.exit_code == 2
    assert "bad.csv, line 1" in result.output and "separated by ';'" in result.output
    assert "Traceback" not in result.output


@pytest.mark.slow
def test_ground_truth_then_metrics(tmp_path):
    make_library(tmp_path / "lib", **GROUPED)
    logs = tmp_path / "logs.csv"
    build_logs().to_csv(logs)
    common = ["-b", "B_Denver", "--start", "01-03", "--days", "1", "--db", str(tmp_path / "bsel.duckdb")]
    common += ["--library", str(tmp_path / "lib")]
    truth = runner.invoke(app, ["ground-truth", *common, "--policies", "3", "--workers", "0", "--best"])
    assert truth.exit_code == 0, truth.output
    summary = json.loads(truth.output[truth.output.index('{"building"') :].splitlines()[0])  # after the bar
    assert summary["reward"] == "site" and summary["building"] == "B_Denver"
    # Best GT: each zone's best stored policy, simulated together against the default
    values = ResultsStore(tmp_path / "bsel.duckdb").ground_truth("B_Denver", "01-03", 1, "all-zones", "site")
    best = values.loc[values.groupby("zone")["value"].idxmax()].set_index("zone")["policy_id"].to_dict()
    b = summary["best_gt"]
    assert b["assignment"] == best and len(best) == 15
    assert b["change_total_kwh"] == pytest.approx(b["total_kwh"] / b["default_total_kwh"] - 1)
    assert f"Best GT: {b['total_kwh']:.1f} kWh against the default's {b['default_total_kwh']:.1f}" in truth.output
    scored = runner.invoke(app, ["metrics", str(logs), *common, "--out", str(tmp_path / "m.csv")])
    assert scored.exit_code == 0, scored.output
    assert "mean over zones" in scored.output and (tmp_path / "m.csv").exists()


def test_select_anchored_at_a_fixed_fraction(tmp_path):
    """`bsel select --anchor F`: every zone gets the library policy acting most like F on its logged steps, the
    file records the anchor, the output says how far the pick acts from it; an anchor outside the action range
    is refused with the field named."""
    make_library(tmp_path / "lib", **GROUPED)
    logs = tmp_path / "logs.csv"
    build_logs().to_csv(logs)
    lib = ["--library", str(tmp_path / "lib")]
    out = tmp_path / "anchored.json"
    result = runner.invoke(app, ["select", str(logs), "-b", "B_Denver", "--anchor", "0.89", "--out", str(out), *lib])
    assert result.exit_code == 0, result.output
    assert "from 0.89" in result.output
    selection = json.loads(out.read_text())
    assert selection["options"]["anchor"] == 0.89
    for zone in selection["zones"].values():
        assert zone["policy_id"].startswith("g2")  # the group acting near 0.89
        assert zone["diagnostics"]["step5_method"] == "anchor"
    refused = runner.invoke(app, ["select", str(logs), "-b", "B_Denver", "--anchor", "1.5", *lib])
    assert refused.exit_code == 2 and "anchor must be a minimum fraction" in refused.output
    assert "Traceback" not in refused.output
    refused = runner.invoke(app, ["select", str(logs), "-b", "B_Denver", "--anchor", "high", *lib])
    assert refused.exit_code == 2 and "give a minimum fraction (0.1 ... 1) or 'best', not 'high'" in refused.output


@pytest.mark.slow
def test_select_anchored_at_the_best_fixed_fraction_of_the_logged_period(tmp_path):
    """`--anchor best` simulates the fixed fractions over the logs' own period (2 days from 01-02) and anchors at
    the best one, the same that `bsel baseline` finds for that period; none beating the default means no anchor."""
    make_library(tmp_path / "lib", **GROUPED)
    logs = tmp_path / "logs.csv"
    build_logs().to_csv(logs)
    out = tmp_path / "best.json"
    args = ["select", str(logs), "-b", "B_Denver", "--anchor", "best", "--out", str(out)]
    args += ["--library", str(tmp_path / "lib")]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    baseline = runner.invoke(app, ["baseline", "-b", "B_Denver", "--start", "01-02", "--days", "2", "--json"])
    assert baseline.exit_code == 0, baseline.output
    best = json.loads(baseline.output.strip().splitlines()[-1])["best"]
    anchor = json.loads(out.read_text())["options"]["anchor"]
    if best is None:
        assert anchor is None
        assert "no fixed fraction beats the building's controller over 2 days from 01-02" in result.output
    else:
        assert anchor == best["fraction"]
        assert f"the best fixed fraction over 2 days from 01-02 (the logged period) is {anchor:g}" in result.output
