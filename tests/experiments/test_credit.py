"""The credit study end to end on a tiny setting: real 1-day one-zone EnergyPlus runs into a real DuckDB store,
real 2-day logs with and without exploration, every credit and method scored against the building's value."""

from __future__ import annotations

import numpy as np
import pytest

from bsel.experiments.credit import (
    CREDIT_COLUMNS,
    STUDY_CREDITS,
    building_truth,
    credit_markdown,
    credit_study,
    sample_across_clusters,
)
from bsel.objective import get_objective
from bsel.ope.methods import METHODS
from bsel.store import ResultsStore

ZONES = ["Core_mid", "Perimeter_bot_ZN_1"]


def test_sample_across_clusters(tiny_library):
    picks = sample_across_clusters(tiny_library, 3, seed=0)
    assert len(picks) == 3 and len(set(picks)) == 3 and np.all(np.diff(picks) > 0)
    np.testing.assert_array_equal(picks, sample_across_clusters(tiny_library, 3, seed=0))
    with pytest.raises(ValueError, match="within 1..4"):
        sample_across_clusters(tiny_library, 5)


@pytest.mark.slow
def test_credit_study_on_two_days(tiny_library, tmp_path):
    store = ResultsStore(tmp_path / "credit.duckdb")
    kw = dict(
        store=store, library=tiny_library, bands=(0.0, 0.2), log_start="01-03", log_days=2, eval_start="01-03",
        eval_days=1, n_policies=3, zones=ZONES, workers=0, log_dir=tmp_path / "logs", progress=False,
    )  # fmt: skip
    study = credit_study(["B_Denver"], **kw)
    m = study.metrics
    assert list(m.columns) == list(CREDIT_COLUMNS)
    assert len(m) == 2 * len(STUDY_CREDITS) * 2 * len(METHODS) * len(ZONES)  # bands, credits, truths, methods, zones
    assert set(m["truth"]) == {"building", "share"} and len(study.agreement) == len(ZONES)
    assert set(m["credit"]) == {c[0] for c in STUDY_CREDITS} and (m["n_policies"] == 3).all()
    assert m["regret@1"].between(0, 1).all() and m["regret@5"].eq(0).all()  # 3 policies: top-5 holds the best
    assert study.setting["runs_simulated"] == 3 * len(ZONES) and len(study.truth) == 3 * len(ZONES)
    noise = study.noise
    assert len(noise) == 2 * len(STUDY_CREDITS) and (noise["credit_std"] > 0).all()
    assert (noise["range_per_step"] >= 0).all() and np.isfinite(noise["signal_to_noise"]).all()
    # the truth is the building's objective value of each one-zone run, not the zone's share
    stored = store.ground_truth("B_Denver", "01-03", 1, "one-zone", "site", tiny_library)
    run = stored.iloc[0]
    kpis = store.kpis([run["run_id"]]).iloc[0].to_dict()
    again = building_truth(store, stored.iloc[:1], "site")
    assert again["value"].iloc[0] == pytest.approx(get_objective("site").value(kpis), rel=1e-12)
    assert again["value"].iloc[0] < run["value"]  # the building spends more than one zone's share
    # resumed: nothing simulated again, the logs read back, the same table
    logs_made = sorted(p.name for p in (tmp_path / "logs").iterdir())
    assert len(logs_made) == 2
    second = credit_study(["B_Denver"], **kw)
    assert second.setting["runs_simulated"] == 0
    assert sorted(p.name for p in (tmp_path / "logs").iterdir()) == logs_made
    np.testing.assert_allclose(second.table["regret@1"], study.table["regret@1"], rtol=0, atol=0)
    text = credit_markdown(study)
    assert "building_cv" in text and "own controller" in text and "+-0.2" in text
