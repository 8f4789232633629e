"""score_policies / rank_zone on the sample logs: batched == per-policy loop, zone and HVAC filters, diagnostics."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from bsel.logs import to_arrays
from bsel.objective import DEFAULT_OBJECTIVE
from bsel.ope import (
    DIAGNOSTIC_COLUMNS,
    METHODS,
    canonical_method,
    rank_zone,
    rank_zones,
    score_methods,
    score_policies,
)

from .conftest import make_bank

ZONE = "Perimeter_bot_ZN_1"


@pytest.fixture(scope="module")
def explore_zone(explore_logs):
    return to_arrays(explore_logs, ZONE)


@pytest.mark.parametrize("method", METHODS)
def test_batched_scores_equal_per_policy_loop(bank, explore_zone, method):
    res = score_policies(method, bank, explore_zone, n_bootstrap=50)
    loop = [score_policies(method, bank.subset([i]), explore_zone, n_bootstrap=50) for i in range(len(bank))]
    np.testing.assert_allclose(res.scores, [r.scores[0] for r in loop], rtol=1e-5, atol=1e-12)
    for col in ("ess", "coverage", "ci_low", "ci_high"):
        np.testing.assert_allclose(
            res.diagnostics[col], [r.diagnostics[col].iat[0] for r in loop], rtol=1e-5, atol=1e-12, equal_nan=True
        )
    assert res.policy_ids == bank.ids


def test_score_methods_share_work_and_match_score_policies(bank, explore_zone):
    together = score_methods(METHODS, bank, explore_zone, n_bootstrap=50)
    for m in METHODS:
        alone = score_policies(m, bank, explore_zone, n_bootstrap=50)
        # exactly equal: a method ranks the same alone as next to the others
        np.testing.assert_array_equal(together[m].scores, alone.scores)
        pd.testing.assert_frame_equal(together[m].diagnostics, alone.diagnostics)


def test_result_record(bank, explore_zone):
    res = score_policies("gk", bank, explore_zone, reward="heating", n_bootstrap=100, random_state=3)
    assert res.method == "gk" and res.scores.shape == (len(bank),) and res.scores.dtype == np.float64
    assert list(res.diagnostics.columns) == list(DIAGNOSTIC_COLUMNS)
    d = res.diagnostics
    assert (d["rows_used"] == len(explore_zone.actions)).all()
    assert ((d["ess"] > 0) & (d["ess"] <= d["rows_used"])).all()
    assert ((d["coverage"] >= 0) & (d["coverage"] <= 1)).all()
    assert (d["ci_low"] <= res.scores).all() and (res.scores <= d["ci_high"]).all()
    info = res.info
    assert info["rows_used"] == len(explore_zone.actions)
    assert info["rows_excluded_hvac_off"] == explore_zone.n_excluded > 0
    assert info["bandwidth"] == 0.3 and info["bins"] > 1 and info["zone"] == ZONE and info["reward"] == "heating"
    for m in ("gn", "snip"):
        g = score_policies(m, bank, explore_zone)
        assert g.diagnostics["ci_low"].isna().all() and np.all(g.scores > 0)


def test_bootstrap_is_seeded_and_contains_estimates(bank, explore_zone):
    for m in ("ipw", "snipw", "gk"):
        a = score_policies(m, bank, explore_zone, random_state=11)
        b = score_policies(m, bank, explore_zone, random_state=11)
        c = score_policies(m, bank, explore_zone, random_state=12)
        pd.testing.assert_frame_equal(a.diagnostics, b.diagnostics)
        assert not np.allclose(a.diagnostics["ci_low"], c.diagnostics["ci_low"], rtol=1e-12, atol=0)
        assert (a.diagnostics["ci_low"] <= a.scores).all() and (a.scores <= a.diagnostics["ci_high"]).all()
    z = score_policies("ipw", bank, explore_zone, n_bootstrap=0)
    assert z.diagnostics["ci_low"].isna().all() and np.all(np.isfinite(z.scores))


def test_zone_filter_really_filters(bank, explore_logs):
    a = to_arrays(explore_logs, "Perimeter_bot_ZN_1")
    b = to_arrays(explore_logs, "Perimeter_top_ZN_3")
    ra = score_methods(METHODS, bank, a, n_bootstrap=0)
    rb = score_methods(METHODS, bank, b, n_bootstrap=0)
    assert ra["gk"].info["zone"] != rb["gk"].info["zone"]
    assert ra["gk"].info["rows_used"] != rb["gk"].info["rows_used"] or not np.array_equal(a.states, b.states)
    for m in METHODS:
        assert not np.allclose(ra[m].scores, rb[m].scores), m


def test_hvac_off_rows_excluded_by_default(bank, explore_logs):
    on = to_arrays(explore_logs, ZONE)  # to_arrays leaves the air-loop-off rows out by default
    full = to_arrays(explore_logs, ZONE, include_hvac_off=True)
    assert len(full.actions) == len(on.actions) + on.n_excluded and on.n_excluded > 0
    a = score_policies("gk", bank, on, n_bootstrap=0)
    assert a.info["rows_used"] == len(on.actions) and a.info["rows_excluded_hvac_off"] == on.n_excluded
    # a caller that asked to_arrays for the off rows gets them scored ...
    b = score_policies("gk", bank, full, n_bootstrap=0)
    assert b.info["rows_used"] == len(full.actions) and b.info["rows_excluded_hvac_off"] == 0
    assert not np.allclose(a.scores, b.scores)
    # ... unless include_hvac_off=False drops them here
    c = score_policies("gk", bank, full, n_bootstrap=0, include_hvac_off=False)
    np.testing.assert_allclose(a.scores, c.scores)
    assert c.info["rows_used"] == a.info["rows_used"] and c.info["rows_excluded_hvac_off"] == on.n_excluded
    with pytest.raises(ValueError, match="include_hvac_off"):
        score_policies("gk", bank, on, include_hvac_off="yes")


def test_deterministic_logs_give_finite_scores_and_say_so(bank, logs):
    for zone in logs.zones:
        d = to_arrays(logs, zone)
        res = score_methods(METHODS, bank, d, reward="heating", n_bootstrap=20)
        for m, r in res.items():
            assert np.all(np.isfinite(r.scores)), (zone, m)
            assert np.all(np.isfinite(r.diagnostics["ess"])), (zone, m)
        assert res["ipw"].info["deterministic_logs"]
        assert any("nearly) constant" in n for n in res["ipw"].info["notes"])
        # one bin, open-ended: every policy puts mass 1 on it and pi_b = 1, so IPW = SNIPW = mean reward
        r = -d.reheat_kwh
        np.testing.assert_allclose(res["ipw"].scores, r.mean(), rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(res["snipw"].scores, r.mean(), rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(res["ipw"].diagnostics["ess"], len(r))


def test_rank_zone_long_table(bank, explore_zone):
    df = rank_zone(["GK", "snip*", "ipw"], bank, explore_zone, n_bootstrap=0)
    assert list(df.columns[:6]) == ["zone", "policy_index", "policy_id", "method", "score", "rank"]
    assert set(DIAGNOSTIC_COLUMNS) <= set(df.columns)
    assert df["method"].tolist() == ["gk"] * 6 + ["snip"] * 6 + ["ipw"] * 6
    for _, g in df.groupby("method"):
        best = g.loc[g["score"].idxmax()]
        assert best["rank"] == 1 and g["rank"].max() <= len(g)
    assert len(rank_zone("all", bank, explore_zone, n_bootstrap=0)) == 5 * len(bank)


def test_rank_zone_ties_keep_bank_order(bank, logs):
    """On constant logs IPW gives every policy the same score: the ranks are 1..P in bank order (the tie rule of
    bsel.selection.rank_all), not all 1."""
    d = to_arrays(logs, logs.zones[0])
    df = rank_zone("ipw", bank, d, n_bootstrap=0)
    assert df["score"].nunique() == 1
    assert df["rank"].tolist() == list(range(1, len(bank) + 1))


def test_rewards_and_options(bank, explore_zone):
    assert score_policies("ipw", bank, explore_zone, n_bootstrap=0).info["reward"] == DEFAULT_OBJECTIVE == "site"
    h = score_policies("ipw", bank, explore_zone, reward="heating", n_bootstrap=0)
    hc = score_policies("ipw", bank, explore_zone, reward="heating+cooling", n_bootstrap=0)
    assert hc.info["reward"] == "heating+cooling" and np.all(hc.scores < h.scores)
    assert score_policies("snipw", bank, explore_zone, reward="3.2", n_bootstrap=0).info["reward"] == "heating+cooling"
    t = score_policies("gk", bank, explore_zone, behaviour="thesis", bandwidth=0.1, n_bootstrap=0)
    assert t.info["behaviour"] == "thesis" and t.info["bandwidth"] == 0.1
    sn = score_policies("gk", bank, explore_zone, reward="heating", self_normalized=True, n_bootstrap=0)
    r = -explore_zone.reheat_kwh
    assert np.all((sn.scores >= r.min()) & (sn.scores <= r.max()))
    # the self-normalised form is the default; the thesis's plain form stays available
    np.testing.assert_array_equal(
        score_policies("gk", bank, explore_zone, reward="heating", n_bootstrap=0).scores, sn.scores
    )
    plain = score_policies("gk", bank, explore_zone, reward="heating", self_normalized=False, n_bootstrap=0)
    assert not np.array_equal(plain.scores, sn.scores)
    with pytest.raises(TypeError, match="unknown OPE option"):
        score_policies("gk", bank, explore_zone, bandwith=0.3)
    with pytest.raises(ValueError, match="unknown OPE method"):
        score_policies("dr", bank, explore_zone)
    with pytest.raises(ValueError, match="unknown objective"):
        score_policies("gk", bank, explore_zone, reward="cooling")
    with pytest.raises(ValueError, match="bandwidth"):
        score_policies("gk", bank, explore_zone, bandwidth=-1.0)
    assert canonical_method("GN*") == "gn" and canonical_method("SNIP*") == "snip"


def test_gradient_methods_leave_the_bank_untouched(explore_zone):
    bank = make_bank(3)
    before = {k: v.clone() for k, v in bank.tensors.items()}
    score_methods(["gn", "snip"], bank, explore_zone)
    for k, v in bank.tensors.items():
        assert torch.equal(v, before[k]) and not v.requires_grad


@pytest.fixture(scope="module")
def bank24():
    return make_bank(24, offset=10)  # several chunks of the fused gradient pass on ~750 rows


@pytest.mark.parametrize("options", [{}, {"include_biases": True, "self_normalized": False, "block_length": 3}])
def test_whole_bank_equals_per_policy_path(bank24, explore_zone, options):
    """The batched path (chunks of policies, shared pieces) gives each policy what it gets scored on its own.

    The actors' means come from a float32 forward pass (eps 1.2e-7) whose matrix kernels sum in an order that
    depends on the batch shape and the CPU; a mean that moves by a few float32 ulps moves a weight, an ESS or a
    score by about 1e-7 relative. rtol 1e-5 holds on any CPU and still fails for any real difference of path
    (a wrong policy, row or chunk offset changes these figures by percent)."""
    whole = rank_zone(METHODS, bank24, explore_zone, n_bootstrap=40, **options)
    cols = ["score", "ess", "coverage", "max_weight_share", "ci_low", "ci_high"]
    for i in range(len(bank24)):
        one = rank_zone(METHODS, bank24.subset([i]), explore_zone, n_bootstrap=40, **options)
        ref = whole[whole["policy_index"] == i].reset_index(drop=True)
        assert one["method"].tolist() == ref["method"].tolist() and (one["policy_id"] == ref["policy_id"]).all()
        np.testing.assert_allclose(one[cols].to_numpy(float), ref[cols].to_numpy(float), rtol=1e-5, atol=1e-12)


def test_threads_split_the_bank_without_changing_results(bank24, explore_zone, monkeypatch):
    import bsel.ope.api as api

    monkeypatch.setattr(api, "MIN_BLOCK_POLICIES", 8)
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        serial = rank_zone(METHODS, bank24, explore_zone, n_bootstrap=40)
        torch.set_num_threads(3)
        assert api._n_workers(len(bank24)) == 3
        split = rank_zone(METHODS, bank24, explore_zone, n_bootstrap=40)
        assert torch.get_num_threads() == 3  # the caller's setting is left as it was
        one = score_policies("snip", bank24, explore_zone)
    finally:
        torch.set_num_threads(before)
    # the same policies and rows in another split: equal up to float32 rounding of the forward pass and float64
    # reassociation of the bootstrap sums (see test_whole_bank_equals_per_policy_path)
    pd.testing.assert_frame_equal(split, serial, check_exact=False, rtol=1e-5, atol=1e-12)
    np.testing.assert_allclose(
        one.scores, serial.loc[serial["method"] == "snip", "score"].to_numpy(), rtol=1e-5, atol=1e-12
    )
    with pytest.raises(ValueError, match="no_support"):
        torch.set_num_threads(2)
        try:
            score_methods(METHODS, bank24, explore_zone, no_support="max")
        finally:
            torch.set_num_threads(before)


def test_rank_zones_in_threads_equal_rank_zone_per_zone(bank24, explore_logs):
    """One zone per thread (each with one torch thread) gives every zone exactly its rank_zone table."""
    zones = [to_arrays(explore_logs, z) for z in ("Perimeter_bot_ZN_1", "Core_mid", "Perimeter_top_ZN_3")]
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        serial = [rank_zone(METHODS, bank24, z, n_bootstrap=40) for z in zones]
        torch.set_num_threads(2)
        threaded = rank_zones(METHODS, bank24, zones, workers=3, n_bootstrap=40)
        assert torch.get_num_threads() == 2  # the caller's setting is left as it was
    finally:
        torch.set_num_threads(before)
    pd.testing.assert_frame_equal(threaded, pd.concat(serial, ignore_index=True))
    assert threaded["zone"].unique().tolist() == [z.zone for z in zones]
    with pytest.raises(ValueError, match="workers"):
        rank_zones(METHODS, bank24, zones, workers=0)
    with pytest.raises(ValueError, match="at least one zone"):
        rank_zones(METHODS, bank24, [])
