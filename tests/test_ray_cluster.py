"""A sweep on a real two-node Ray cluster started with ``ray start`` on this machine: the building's files travel
through Ray (the driver's copies are deleted mid-sweep), a node is killed mid-sweep, its runs are retried on the
other node, and every run is in the DuckDB store on the head exactly once."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest

from bsel.buildings import get_building
from bsel.parallel import SHIPPED_FILES_DIR
from bsel.ray_cluster import LocalCluster
from bsel.selection import Assignment
from bsel.selection.assignment import fixed_id
from bsel.store import ResultsStore
from bsel.validation.candidates import simulate_candidates

pytestmark = pytest.mark.slow


def test_a_sweep_survives_a_node_killed_mid_sweep_without_a_shared_file_system(tmp_path):
    bundled = get_building("B_SF")
    private = tmp_path / "driver-only"
    private.mkdir()
    model = shutil.copy(bundled.model_path, private / bundled.model_path.name)
    weather = shutil.copy(bundled.weather_path, private / bundled.weather_path.name)
    spec = dataclasses.replace(bundled, model_path=Path(model), weather_path=Path(weather))
    zones = spec.load().zone_names
    fractions = (0.2, 0.25, 0.3, 0.35, 0.4, 0.45)
    assignments = {f"u{f:.2f}": Assignment({z: fixed_id(f) for z in zones}) for f in fractions}
    store = ResultsStore(tmp_path / "head.duckdb")
    done: list[str] = []

    with LocalCluster(nodes=2, cpus_per_node=1) as cluster:

        def on_done(label, out):
            done.append(label)
            if len(done) == 1:  # mid-sweep: the driver's files go, and the second machine fails
                shutil.rmtree(private)
                cluster.kill_node(1)

        outputs = simulate_candidates(
            spec,
            "01-10",
            1,
            assignments=assignments,
            ray_address=cluster.address,
            store=store,
            group_id="cluster-sweep",
            kind="candidate",
            on_done=on_done,
        )
    assert sorted(outputs) == sorted(assignments) and sorted(done) == sorted(assignments)
    runs = store.list_runs(group_id="cluster-sweep")
    assert len(runs) == len(assignments) and (runs["status"] == "done").all()  # none lost, none twice
    assert sorted(runs["label"].str.rsplit(": ", n=1).str[-1]) == sorted(assignments)
    # the tasks read the files the driver shipped (the worker's cache, by content digest)
    assert any(p.name == bundled.model_path.name for p in SHIPPED_FILES_DIR.glob("*/*"))
    # the same run wherever it ran: the cluster's result of one candidate is this process's own
    here = simulate_candidates(bundled, "01-10", 1, assignments={"u0.30": assignments["u0.30"]}, workers=0)
    assert outputs["u0.30"].kpis["total_kwh"] == pytest.approx(here["u0.30"].kpis["total_kwh"], rel=1e-9)
