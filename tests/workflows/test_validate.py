"""One validation through both front ends, ``bsel validate`` and the app's validation job
(:func:`bsel.app.tasks.run_validation`): both call :func:`bsel.workflows.validate.validate_selection` and give the
same JSON report (real EnergyPlus, 1 simulated day of B_Denver, two zones, the guard on, a real DuckDB file)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from bsel.app.tasks import run_validation
from bsel.buildings import get_building
from bsel.cli import app
from bsel.selection import SelectionConfig
from bsel.workflows.select import select_policies
from bsel.workflows.validate import ValidateOptions
from tests.factories import GROUPED, make_library
from tests.selection.test_two_step import build_logs

#: What differs between two runs of the same validation: ids of the stored runs and wall-clock times.
VOLATILE = ("group_id", "run_ids", "wall_s")


def _stable(report: dict) -> dict:
    out = {k: v for k, v in report.items() if k not in VOLATILE}
    for part in ("guarded", "refined", "baseline"):
        if isinstance(out.get(part), dict):
            out[part] = {k: v for k, v in out[part].items() if k not in VOLATILE}
    return out


@pytest.mark.slow
def test_cli_and_app_job_give_the_same_report(tmp_path):
    spec = get_building("B_Denver")
    library = make_library(tmp_path / "lib", **GROUPED)
    selection = select_policies(spec, library, build_logs(), SelectionConfig(step5_method="snip", top_k=3, seed=1))
    sel_path = tmp_path / "selection.json"
    selection.to_json(sel_path)
    common = {"start": "01-16", "days": 1, "refine": False, "workers": 0}

    result = CliRunner().invoke(
        app,
        [
            *("validate", "--selection", str(sel_path), "-b", "B_Denver", "--start", common["start"]),
            *("--days", "1", "--no-refine", "--workers", "0", "--db", str(tmp_path / "cli.duckdb")),
            *("--library", str(tmp_path / "lib"), "--json"),
        ],
    )
    assert result.exit_code == 0, result.output
    from_cli = json.loads(result.output.strip().splitlines()[-1])

    messages = []
    params = {
        "building": "B_Denver",
        "selection": selection.to_dict(),
        "library_folders": [["lib", str(tmp_path / "lib")]],
        "store_path": str(tmp_path / "app.duckdb"),
        **common,
    }
    from_app = run_validation(params, lambda done, total, message: messages.append((done, total, message)))

    assert from_cli["format"] == "bsel-validation/1" and from_cli["guarded"] is not None
    assert from_cli["refined"] is None  # --no-refine / "refine": False
    assert _stable(from_cli) == _stable(from_app)
    # the job's progress ends at its last phase of the workflow's count
    assert messages[-1][1] == ValidateOptions(guard=True, refine=False).phases() == 4


def test_a_run_of_what_ships_is_needed_only_when_no_stored_run_holds_it():
    from types import SimpleNamespace

    from bsel.workflows.validate import shipped_run_needed

    pick = {"A": "p1", "B": "p2", "C": None}

    def report(shipped):
        guarded = None if shipped is None else SimpleNamespace(assignment=shipped)
        return SimpleNamespace(assignment=pick, guarded=guarded)

    assert not shipped_run_needed(report(None))  # no guard: the pick ships, its run is stored
    assert not shipped_run_needed(report({"A": "p1", "B": "p2"}))  # the pick as it was: the selected run
    assert not shipped_run_needed(report({"A": None, "B": None}))  # the building's controller: the default run
    assert shipped_run_needed(report({"A": "p1", "B": None}))  # a zone handed back
    assert shipped_run_needed(report({"A": "fixed:0.40", "B": "p2"}))  # refined


@pytest.mark.slow
def test_what_ships_is_stored_with_its_time_series(tmp_path):
    """A one-day validation of two zones of B_SF whose refinement turns the pick into constant fractions the guard
    keeps: the assignment that ships is simulated once more and stored in the validation's group (controller
    ``guarded``) with its per-zone results and time series, and its KPIs are the guard's (the same simulation)."""
    import pandas as pd

    from bsel.logs import load_logs
    from bsel.store import ResultsStore
    from bsel.workflows.validate import SHIPPED_CONTROLLER, validate_selection
    from tests.app import TINY_LIBRARY

    spec = get_building("B_SF")
    library = make_library(tmp_path / "lib", **TINY_LIBRARY)
    zones = ["Perimeter_bot_ZN_2", "Perimeter_top_ZN_2"]
    frame = pd.read_csv("sample_logs/B_SF_jan.csv")
    t = pd.to_datetime(frame["timestamp"])
    frame[frame["zone"].isin(zones) & (t >= "2017-01-03") & (t < "2017-01-06")].to_csv(tmp_path / "l.csv", index=False)
    logs = load_logs(tmp_path / "l.csv", zones=spec.load().zone_names)
    selection = select_policies(spec, library, logs, SelectionConfig())
    store = ResultsStore(tmp_path / "s.duckdb")
    phases = []
    outcome = validate_selection(
        spec,
        selection,
        library,
        store,
        ValidateOptions(start="01-03", days=1, refine_budget=20),
        progress=lambda phase, _k, _n: phases.append(phase),
    )
    report = outcome.report
    shipped = {z: p for z, p in report.guarded.assignment.items() if p is not None}
    assert shipped and shipped != {z: p for z, p in report.assignment.items() if p is not None}
    run_id = report.run_ids[SHIPPED_CONTROLLER]
    run = store.get_run(run_id)
    assert (run["kind"], run["controller"], run["group_id"]) == ("validation", "guarded", report.group_id)
    assert "shipped" in phases
    # the same simulation as the guard's last one (same model, period and assignment; constant fractions, so no
    # network whose thread count could reorder a sum): the same sums in the same order, equal to float64 rounding
    kpis = store.kpis(run_id).iloc[0]
    for k in ("total_kwh", "discomfort_kh", "ventilation_short_h"):
        assert kpis[k] == pytest.approx(report.guarded.kpis[k], rel=1e-9, abs=1e-12), k
    zone_results = store.zone_results(run_id).set_index("zone")
    stored_ids = [None if pd.isna(p) else p for p in zone_results.loc[zones, "policy_id"]]  # NaN: the default
    assert stored_ids == [report.guarded.assignment[z] for z in zones]
    series = store.timeseries(run_id)
    assert len(series) == 96 * len(spec.load().zone_names)  # one day of 15-minute steps, every zone
    # the zones' step shares of the metered HVAC energy add up to the run's total (a float64 sum of 1 440 shares,
    # each split by air flow: far inside 1e-6 on any CPU)
    assert series["hvac_kwh"].sum() == pytest.approx(kpis["total_kwh"], rel=1e-6)
