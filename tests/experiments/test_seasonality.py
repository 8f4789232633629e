"""The seasonality study under tiny budgets (real 1-day EnergyPlus runs)."""

from __future__ import annotations

import pytest

from bsel.buildings import get_building
from bsel.experiments.seasonality import SeasonalityBudget, chains_frame, seasonality_study
from bsel.experiments.thesis import BUDGETS
from bsel.store import ResultsStore


def test_budget_validation_and_reductions():
    with pytest.raises(ValueError, match="unknown approaches"):
        SeasonalityBudget(approaches=("Magic",))
    b = SeasonalityBudget(log_months=(1, 7), log_days=7, eval_months=(1,), eval_days=2, n_policies=10)
    text = " ".join(b.reductions())
    assert "months [1, 7]" in text and "7 day(s)" in text and "10 library policies" in text
    assert b.eval_periods() == [("01-01", 2)]
    assert SeasonalityBudget(eval_months=(1, 4), eval_days=2, first_day="monday").eval_periods() == [
        ("01-02", 2),
        ("04-03", 2),
    ]
    assert set(BUDGETS) == {"tiny", "small", "medium", "full"}


def test_stored_chains_are_not_reused_for_retrained_weights(tiny_library, tmp_path):
    """A chain's stored result is found by a hash of its config and the library's (id, digest) pairs: the same
    ids with new weights (a retrained library) hash differently."""
    from bsel.experiments.seasonality import Chain, _chain_hash
    from tests.factories import make_library

    retrained = make_library(tmp_path / "retrained", n_policies=4, seed=10)
    assert retrained.ids == tiny_library.ids
    spec = get_building("B_Denver")
    chain = Chain("Default", "Default", False, None, "default", spec, tiny_library, (("01-02", 1),))
    same = Chain("Default", "Default", False, None, "default", spec, make_library(tmp_path / "copy"), (("01-02", 1),))
    assert _chain_hash(chain, tiny_library) == _chain_hash(same, same.library)
    assert _chain_hash(chain, tiny_library) != _chain_hash(chain, retrained)


@pytest.mark.slow
def test_tiny_seasonality_study_in_process(tiny_library, tmp_path):
    budget = SeasonalityBudget(
        log_months=(1,),
        log_days=1,
        eval_months=(1,),
        eval_days=1,
        first_day="monday",
        top_k=2,
        approaches=("SimplePolicyTransfer",),
        replacements=("Ensemble-median", "UCB", "Guard"),
        replacement_bases=("SimplePolicyTransfer",),
        ucb_interval_steps=24,
        selection={"n_bootstrap": 0, "k_clusters": 2, "n_representatives": 1},
    )
    store = ResultsStore(tmp_path / "bsel.duckdb")
    res = seasonality_study(get_building("B_Denver"), tiny_library, budget, store=store, workers=0, progress=False)
    got = set(zip(res.rows["approach"], res.rows["oracle"], strict=True))
    assert got == {
        ("Default", False),
        ("Best GT", False),
        ("SimplePolicyTransfer", False),
        ("SimplePolicyTransfer", True),
        ("Ensemble-median (SimplePolicyTransfer)", False),
        ("UCB (SimplePolicyTransfer)", False),
        ("Guard (SimplePolicyTransfer)", False),
    }
    assert res.rows["total_kwh"].gt(0).all()
    default = res.summary.set_index(["approach", "oracle"]).loc[("Default", False)]
    assert default["change_vs_default"] == 0
    # Best GT deploys the per-zone best policy of the ground truth
    gt = store.ground_truth("B_Denver", "01-02", 1, "all-zones", "heating", tiny_library)  # the first Monday
    best = gt.loc[gt.groupby("zone")["value"].idxmax()].set_index("zone")["policy_id"].to_dict()
    chain = next(c for c in res.chains if c["key"] == "Best GT")
    assert chain["assignments"][0] == best
    ucb = next(c for c in res.chains if c["key"].startswith("UCB"))
    assert set(ucb["extra"]["ucb_best"]) == set(best)
    # the guard ran over the logs' own period, which is here the evaluated one: never worse than the default there
    guarded = next(c for c in res.chains if c["key"].startswith("Guard"))
    transfer = next(c for c in res.chains if c["key"].startswith("SimplePolicyTransfer m"))
    decided = guarded["extra"]["guard"]
    assert decided["choice"] in ("selected", "kept zones", "default") and decided["period"] == ["01-02", 1]
    picked = transfer["assignments"][0]
    assert all(p is None or p == picked[z] for z, p in guarded["assignments"][0].items())
    assert decided["zones_kept"] == sum(p is not None for p in guarded["assignments"][0].values())
    rows = res.rows.set_index("approach")
    assert rows.loc["Guard (SimplePolicyTransfer)", "total_kwh"] <= rows.loc["Default", "total_kwh"] + 1e-6
    periods = chains_frame(res)
    assert set(periods["key"]) == {c["key"] for c in res.chains} and (periods["days"] == 1).all()
    runs = store.list_runs(kind="seasonality")
    assert len(runs) == len(res.rows) and set(runs["status"]) == {"done"}
