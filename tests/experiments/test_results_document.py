"""The results document at the tiny budget (real 1-day EnergyPlus runs, real PPO, a real DuckDB file): every part
is written, and one row of each table is what the CLI gives for the same inputs."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from typer.testing import CliRunner

from bsel.cli import app
from bsel.experiments.thesis import PARTS, run_thesis_experiments

cli = CliRunner()


def _invoke(args, stdout_only: bool = False):
    """The command's output (``stdout_only``: without the progress bars it writes to stderr)."""
    result = cli.invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    return result.stdout if stdout_only else result.output


@pytest.fixture(scope="module")
def document(tiny_library, ray_local, tmp_path_factory):
    root = tmp_path_factory.mktemp("document")
    summary = run_thesis_experiments(
        root / "docs", "tiny", library=tiny_library, store_path=root / "bsel.duckdb", workers=2, progress=False
    )
    return root, summary


@pytest.mark.slow
def test_every_part_is_written_and_a_rerun_simulates_nothing(document, tiny_library):
    root, summary = document
    text = (root / "docs" / "THESIS_RESULTS.md").read_text()
    assert text.startswith("# Results") and "do not edit by hand" in text and "budget: `tiny`" in text
    for heading in ("## 1. Headroom", "## 2. Ranking", "## 3. Transfer", "## 4. Retraining", "## 5. Seasonality",
                    "## 6. Cost"):  # fmt: skip
        assert heading in text
    for name in ("headroom", "exploration", "transfer", "retraining", "seasonality"):
        assert (root / "docs" / f"results_{name}.png").stat().st_size > 0
        assert len(pd.read_csv(root / "docs" / f"results_{name}.csv")) > 0
    cost = pd.DataFrame(summary["cost"]).set_index("part")
    assert list(cost.index) == [*PARTS, "total"] and cost.loc["headroom", "simulated"] > 0
    again = run_thesis_experiments(
        root / "again", "tiny", library=tiny_library, store_path=root / "bsel.duckdb", workers=2, progress=False,
        parts=("headroom", "transfer", "retraining"),
    )  # fmt: skip
    rerun = pd.DataFrame(again["cost"]).set_index("part")
    assert rerun.loc["total", "simulated"] == 0 and rerun.loc["total", "reused"] > 0
    first = pd.read_csv(root / "docs" / "results_headroom.csv")
    pd.testing.assert_frame_equal(first, pd.read_csv(root / "again" / "results_headroom.csv"))


@pytest.mark.slow
def test_one_row_of_each_table_matches_the_cli(document, tiny_library, tmp_path):
    root, _ = document
    docs, db, lib = root / "docs", root / "bsel.duckdb", tiny_library.directory
    # 1. headroom: the best fixed fraction is what `bsel baseline` finds
    base = _invoke(["baseline", "-b", "B_Denver", "--start", "01-03", "--days", "1", "--json"])
    (tmp_path / "base.json").write_text(base)
    baseline = json.loads(base.splitlines()[-1])
    headroom = pd.read_csv(docs / "results_headroom.csv").set_index("controller")
    default = headroom.loc["Default"]
    assert default["total_kwh"] == pytest.approx(baseline["default"]["total_kwh"], rel=1e-9)
    row = headroom.loc["Best fixed fraction"]
    if baseline["best"] is None:  # none beats the default: the row repeats the default's
        assert row["detail"].startswith("none beats the default")
        assert row["total_kwh"] == pytest.approx(baseline["default"]["total_kwh"], rel=1e-9)
    else:
        assert row["detail"].startswith(f"{baseline['best']['fraction']:g} ")
        assert row["total_kwh"] == pytest.approx(baseline["best"]["total_kwh"], rel=1e-9)
    # 2. ranking: the own-controller logs, GK, reward 3.1, per zone as `bsel metrics` gives it
    logs = tmp_path / "logs.csv"
    _invoke(["logs", "generate", "B_Denver", "--start", "01-02", "--days", "2", "--out", logs])
    _invoke(["metrics", logs, "-b", "B_Denver", "--start", "01-03", "--days", "1", "--objective", "heating",
             "--db", db, "--library", lib, "--out", tmp_path / "metrics.csv"])  # fmt: skip
    ours = pd.read_csv(docs / "results_exploration.csv")
    ours = ours[(ours["band"] == 0) & (ours["objective"] == "heating") & (ours["method"] == "gk")]
    theirs = pd.read_csv(tmp_path / "metrics.csv")
    theirs = theirs[theirs["method"] == "gk"]
    joined = ours.merge(theirs, on="zone", suffixes=("", "_cli"))
    assert len(joined) == 15
    pd.testing.assert_series_equal(joined["regret@1"], joined["regret@1_cli"], check_names=False)
    pd.testing.assert_series_equal(joined["spearman"], joined["spearman_cli"], check_names=False)
    # 3. transfer: GK -> SNIP* for `site`, selected and validated by the CLI
    _invoke(["select", logs, "-b", "B_Denver", "--library", lib, "--clusters", "2", "--out", tmp_path / "sel.json"])
    report = _invoke(["validate", "--selection", tmp_path / "sel.json", "-b", "B_Denver", "--start", "01-03",
                      "--days", "1", "--library", lib, "--db", tmp_path / "v.duckdb", "--no-refine",
                      "--json"])  # fmt: skip
    validated = json.loads(report.splitlines()[-1])
    transfer = pd.read_csv(docs / "results_transfer.csv")
    row = transfer[(transfer["objective"] == "site") & (transfer["controller"] == "GK-SNIP*")].iloc[0]
    assert row["total_kwh"] == pytest.approx(validated["selected"]["total_kwh"], rel=1e-9)
    assert row["discomfort_kh"] == pytest.approx(validated["selected"]["discomfort_kh"], rel=1e-9)
    # 4. retraining: the document's table row is `bsel finetune-report`'s
    out = _invoke(
        ["finetune-report", root / "study-tiny" / "retraining" / "B_Denver", "--baseline", tmp_path / "base.json"]
    )
    line = next(x for x in out.splitlines() if x.startswith("| transfer "))
    assert line in (docs / "THESIS_RESULTS.md").read_text()


@pytest.mark.slow
def test_the_seasonality_table_matches_the_cli(document, tiny_library, tmp_path):
    """Part 5 recomputed by `bsel experiments seasonality` from a fresh store: the same annual energy per chain,
    and the document's "vs Default" column is the CLI's change."""
    root, _ = document
    out = _invoke(["experiments", "seasonality", "-b", "B_Denver", "--budget", "tiny", "--library",
                   tiny_library.directory, "--db", tmp_path / "s.duckdb", "--out", tmp_path / "s.csv"],
                  stdout_only=True)  # fmt: skip
    printed = json.loads(out.splitlines()[-1])
    assert printed["budget"] == "tiny" and printed["n_policies"] == len(tiny_library.ids)
    cli_summary = pd.DataFrame(printed["summary"]).set_index(["approach", "oracle"])
    ours = pd.read_csv(root / "docs" / "results_seasonality.csv")
    assert {"Default", "Best GT", "Guard (SimplePolicyTransfer)"} <= set(ours["approach"])
    theirs = pd.read_csv(tmp_path / "s.csv")
    key = ["approach", "oracle", "log_month"]
    joined = ours.merge(theirs, on=key, suffixes=("", "_cli"), validate="one_to_one")
    assert len(joined) == len(ours) == len(theirs)
    pd.testing.assert_series_equal(joined["total_kwh"], joined["total_kwh_cli"], check_names=False, rtol=1e-9)
    text = (root / "docs" / "THESIS_RESULTS.md").read_text()
    section = text[text.index("## 5. Seasonality") : text.index("## 6. Cost")]
    guard = cli_summary.loc[("Guard (SimplePolicyTransfer)", False)]
    row = next(x for x in section.splitlines() if x.startswith("| Guard (SimplePolicyTransfer) | no |"))
    assert f" {100 * guard['change_vs_default']:+.1f} % " in row
    assert f" {guard['mean'] / 1000:.3f} " in row
