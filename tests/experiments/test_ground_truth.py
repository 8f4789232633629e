"""Ground truth of a tiny library through Ray (2 workers, real 1-day EnergyPlus runs), resumed, both protocols,
the metrics table, and a retrained library (same ids, new weights) that never uses the old weights' values."""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest

from bsel.buildings import get_building
from bsel.experiments.ground_truth import (
    PROTOCOLS,
    best_assignment,
    compare_protocols,
    ground_truth,
    library_subset,
    metrics_table,
    pick_policies,
    summarize_metrics,
)
from bsel.store import ResultsStore
from tests.factories import make_library

START, DAYS = "01-03", 1


@pytest.fixture(scope="module")
def gt_store(tiny_library, ray_local, tmp_path_factory):
    """A store holding the all-zones ground truth of the tiny library (the sweep itself is tested below)."""
    store = ResultsStore(tmp_path_factory.mktemp("gt") / "bsel.duckdb")
    spec = get_building("B_Denver")
    first = ground_truth(
        spec, tiny_library, START, DAYS, "all-zones", "heating", workers=2, store=store, progress=False
    )
    return store, first


@pytest.mark.slow
def test_all_zones_sweep_on_ray_then_resume_does_nothing(gt_store, tiny_library):
    store, first = gt_store
    spec = get_building("B_Denver")
    n_zones = len(spec.load().zone_names)
    assert (first.n_tasks, first.n_run, first.n_skipped, first.n_failed) == (4, 4, 0, 0)
    assert len(first.values) == 4 * n_zones
    assert (first.values["value"] <= 0).all()
    digest_of = dict(zip(tiny_library.ids, tiny_library.policy_digests, strict=True))
    assert (first.values["policy_digest"] == first.values["policy_id"].map(digest_of)).all()

    runs = store.list_runs(kind="ground_truth")
    assert len(runs) == 4 and set(runs["status"]) == {"done"}
    # both rewards are stored from the same runs; cooling is the zone's air loop's, added in full
    heat = store.ground_truth("B_Denver", START, DAYS, "all-zones", "heating").set_index(["policy_id", "zone"])
    both = store.ground_truth("B_Denver", START, DAYS, "all-zones", "heating+cooling").set_index(["policy_id", "zone"])
    assert (both["value"] <= heat["value"].reindex(both.index) + 1e-12).all()
    zr = store.zone_results(runs["run_id"].iloc[0])
    pid = zr["policy_id"].iloc[0]
    assert (zr["policy_id"] == pid).all()
    assert heat.loc[(pid, zr["zone"].iloc[0]), "value"] == pytest.approx(-zr["reheat_kwh"].iloc[0])

    again = ground_truth(
        spec, tiny_library, START, DAYS, "all-zones", "heating", workers=2, store=store, progress=False
    )
    assert (again.n_run, again.n_skipped) == (0, 4)
    assert len(store.list_runs(kind="ground_truth")) == 4
    # the other reward's setting was filled by the same runs: nothing to do either
    other = ground_truth(
        spec, tiny_library, START, DAYS, "all-zones", "heating+cooling", workers=2, store=store, progress=False
    )
    assert other.n_run == 0 and len(other.values) == 4 * n_zones


def test_one_zone_protocol_and_comparison(gt_store, tiny_library):
    store, _ = gt_store
    spec = get_building("B_Denver")
    zones = ["Core_mid", "Perimeter_bot_ZN_1"]
    res = ground_truth(
        spec,
        tiny_library,
        START,
        DAYS,
        "one-zone",
        "heating",
        policies=3,
        zones=zones,
        workers=2,
        store=store,
        progress=False,
    )
    assert (res.n_tasks, res.n_run) == (6, 6)
    assert set(res.values["zone"]) == set(zones) and len(res.values) == 6
    zr = store.zone_results(res.values["run_id"].iloc[0])
    assert zr["policy_id"].notna().sum() == 1  # one zone controlled, the rest default
    cmp = compare_protocols(store, "B_Denver", START, DAYS, "heating", digests=tiny_library)
    assert list(cmp["zone"]) == sorted(zones) and (cmp["n_policies"] == 3).all()
    assert np.isfinite(cmp.attrs["mean_spearman"]) or cmp["spearman"].isna().all()


def test_metrics_table_and_best_assignment(gt_store, tiny_library):
    store, first = gt_store
    truth = first.values
    rng = np.random.default_rng(0)
    scores = pd.concat(
        [
            truth.assign(method="oracle", score=truth["value"]),
            truth.assign(method="reversed", score=-truth["value"]),
            truth.assign(method="noise", score=rng.normal(size=len(truth))),
        ]
    )
    table = metrics_table(store, "B_Denver", START, DAYS, "all-zones", "heating", scores, digests=tiny_library)
    oracle = table[table["method"] == "oracle"]
    assert (oracle["regret@1"] == 0).all()
    assert ((oracle["spearman"] == 1) | oracle["spearman"].isna()).all()
    rev = table[table["method"] == "reversed"]
    assert ((rev["spearman"] == -1) | rev["spearman"].isna()).all()
    summary = summarize_metrics(table)
    assert set(summary["method"]) == {"oracle", "reversed", "noise"}
    best = best_assignment(truth)
    for zone, pid in best.items():
        z = truth[truth["zone"] == zone]
        assert z.loc[z["value"].idxmax(), "policy_id"] == pid
    with pytest.raises(LookupError, match="no ground truth"):
        metrics_table(store, "B_SF", START, DAYS, "all-zones", "heating", scores, digests=tiny_library)


def test_pick_policies(tiny_library):
    assert pick_policies(tiny_library, None).tolist() == [0, 1, 2, 3]
    assert pick_policies(tiny_library, 2).tolist() == [0, 1]
    s = pick_policies(tiny_library, 2, sample=True, seed=3)
    assert len(s) == 2 and s.tolist() == pick_policies(tiny_library, 2, sample=True, seed=3).tolist()
    assert pick_policies(tiny_library, [tiny_library.ids[3], 1]).tolist() == [1, 3]


def test_retrained_library_is_simulated_again(gt_store, tiny_library, tmp_path):
    """A store holding the tiny library's values neither skips nor returns them for a retrained library (same
    ids, new weights): its policy is simulated again, and both versions' values are kept apart."""
    stored, first = gt_store
    shutil.copy(stored.path, tmp_path / "bsel.duckdb")  # leave the module's store alone
    store = ResultsStore(tmp_path / "bsel.duckdb")
    retrained = make_library(tmp_path / "retrained", n_policies=4, seed=10)
    assert retrained.ids == tiny_library.ids
    spec = get_building("B_Denver")
    kwargs = dict(policies=[retrained.ids[0]], zones=["Core_mid"], workers=2, store=store, progress=False)
    res = ground_truth(spec, retrained, START, DAYS, "all-zones", "heating", **kwargs)
    assert (res.n_tasks, res.n_skipped, res.n_run) == (1, 0, 1)
    assert list(res.values["policy_digest"]) == [retrained.policy_digests[0]]
    old = first.values.set_index(["policy_id", "zone"]).loc[(retrained.ids[0], "Core_mid")]
    assert res.values["run_id"].iloc[0] != old["run_id"]
    # the old weights' values are untouched; the new ones resume
    again = store.ground_truth("B_Denver", START, DAYS, "all-zones", "heating", tiny_library)
    pd.testing.assert_frame_equal(again, first.values)
    assert (ground_truth(spec, retrained, START, DAYS, "all-zones", "heating", **kwargs).n_skipped) == 1


def test_stored_truth_of_other_weights_is_never_used(tiny_library, tmp_path):
    """No simulation: values stored for the tiny library's weights are invisible to a retrained library with the
    same ids in the metrics table and the protocol comparison; a subset keeps its policies' digests."""
    retrained = make_library(tmp_path / "retrained", n_policies=4, seed=10)
    assert retrained.ids == tiny_library.ids
    assert not set(retrained.policy_digests) & set(tiny_library.policy_digests)
    sub = library_subset(tiny_library, [1, 3])
    assert sub.policy_digests == (tiny_library.policy_digests[1], tiny_library.policy_digests[3])

    store = ResultsStore(tmp_path / "bsel.duckdb")
    zones = ("Core_mid", "Core_top")
    rows = [
        {
            "building": "B_Denver",
            "period_start": START,
            "days": DAYS,
            "protocol": protocol,
            "reward": "heating",
            "policy_id": pid,
            "policy_digest": digest,
            "zone": zone,
            "value": -float(i + j),
        }
        for protocol in PROTOCOLS
        for i, (pid, digest) in enumerate(zip(tiny_library.ids, tiny_library.policy_digests, strict=True))
        for j, zone in enumerate(zones)
    ]
    store.put_ground_truth(pd.DataFrame(rows))
    setting = ("B_Denver", START, DAYS, "all-zones", "heating")
    truth = store.ground_truth(*setting, tiny_library)
    scores = truth.assign(method="oracle", score=truth["value"])
    assert (metrics_table(store, *setting, scores, digests=tiny_library)["regret@1"] == 0).all()
    with pytest.raises(LookupError, match="simulated with other weights"):
        metrics_table(store, *setting, scores, digests=retrained)
    assert list(compare_protocols(store, *setting[:3], digests=tiny_library)["n_policies"]) == [4, 4]
    assert list(compare_protocols(store, *setting[:3], digests=sub)["n_policies"]) == [2, 2]
    assert compare_protocols(store, *setting[:3], digests=retrained).empty
    assert store.has_ground_truth(*setting, retrained) == set()
