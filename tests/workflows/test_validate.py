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
from bsel.policies import PolicyLibrary
from bsel.selection import SelectionConfig
from bsel.workflows.select import select_policies
from bsel.workflows.validate import ValidateOptions
from tests.selection.test_two_step import build_library, build_logs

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
    build_library(tmp_path / "lib")
    library = PolicyLibrary.load(tmp_path / "lib")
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
