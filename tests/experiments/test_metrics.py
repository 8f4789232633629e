"""Ranking metrics against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from bsel.ope.metrics import ranking_metrics, regret_at_k, spearman

TRUE = np.array([-10.0, -5.0, -8.0, -1.0, -3.0])  # best is index 3 (-1), worst index 0 (-10): range 9


def test_perfect_ranking():
    scores = TRUE * 2 + 7  # any increasing transform
    assert spearman(scores, TRUE) == pytest.approx(1.0)
    for k in (1, 2, 5, 10):
        assert regret_at_k(scores, TRUE, k) == 0.0


def test_reversed_ranking_is_negative_not_hidden():
    scores = -TRUE
    assert spearman(scores, TRUE) == pytest.approx(-1.0)  # the published code's abs() would give +1
    assert regret_at_k(scores, TRUE, 1) == pytest.approx(1.0)  # top-1 by score is the worst policy
    assert regret_at_k(scores, TRUE, 4) == pytest.approx((-1 - -3) / 9)
    assert regret_at_k(scores, TRUE, 5) == 0.0


def test_hand_made_regret():
    # score order: p0 (-10), p2 (-8), p4 (-3), p1 (-5), p3 (-1)
    scores = np.array([0.9, 0.5, 0.8, 0.1, 0.7])
    assert regret_at_k(scores, TRUE, 1) == pytest.approx(9 / 9)
    assert regret_at_k(scores, TRUE, 2) == pytest.approx(7 / 9)  # best kept -8
    assert regret_at_k(scores, TRUE, 3) == pytest.approx(2 / 9)  # best kept -3
    assert regret_at_k(scores, TRUE, 4) == pytest.approx(2 / 9)
    assert regret_at_k(scores, TRUE, 5) == 0.0
    # ranks of scores [5, 2, 4, 1, 3] vs true [1, 3, 2, 5, 4]: d^2 = 16+1+4+16+1 = 38
    assert spearman(scores, TRUE) == pytest.approx(1 - 6 * 38 / (5 * 24))


def test_ties():
    # ranks with ties: scores [1, 2.5, 2.5, 4] vs [1, 2, 3, 4]: Pearson of the ranks = 4.5 / sqrt(4.5 * 5)
    assert spearman([1, 2, 2, 3], [1, 2, 3, 4]) == pytest.approx(4.5 / math.sqrt(22.5))
    assert spearman([1, 2, 2, 3], [1, 2, 3, 4]) == pytest.approx(stats.spearmanr([1, 2, 2, 3], [1, 2, 3, 4])[0])
    # tie at the cut: p1 and p2 share the top score; the pessimistic break keeps the worse one at k=1
    truth = [0.0, 5.0, 10.0]
    assert regret_at_k([1.0, 3.0, 3.0], truth, 1) == pytest.approx(0.5)
    assert regret_at_k([1.0, 3.0, 3.0], [0.0, 10.0, 5.0], 1) == pytest.approx(0.5)  # order does not matter
    assert regret_at_k([1.0, 3.0, 3.0], truth, 2) == 0.0
    assert regret_at_k([2.0, 2.0, 2.0], truth, 1) == 1.0  # constant scores earn nothing
    assert regret_at_k([1.0, 2.0, 3.0], [4.0, 4.0, 4.0], 1) == 0.0  # all policies equal: no regret


@pytest.mark.parametrize(
    ("scores", "truth"),
    [
        ([1.0], [2.0]),
        ([], []),
        ([1.0, 1.0, 1.0], [1.0, 2.0, 3.0]),
        ([1.0, 2.0], [3.0, 3.0]),
        ([1, np.nan], [1, 2]),
    ],
)
def test_spearman_undefined_is_nan(scores, truth):
    assert math.isnan(spearman(scores, truth))


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: spearman([1, 2], [1, 2, 3]), "same length"),
        (lambda: spearman([[1, 2]], [[1, 2]]), "1-D"),
        (lambda: regret_at_k([1, 2], [1, 2], 0), "positive integer"),
        (lambda: regret_at_k([1, 2], [1, 2], 1.5), "positive integer"),
        (lambda: regret_at_k([1, 2], [1, 2, 3], 1), "same length"),
    ],
)
def test_invalid_inputs(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_regret_nan_cases():
    assert math.isnan(regret_at_k([], [], 1))
    assert math.isnan(regret_at_k([1.0, np.nan], [1.0, 2.0], 1))


def test_ranking_metrics_per_zone_and_method():
    policies = [f"p{i}" for i in range(5)]
    truth = pd.DataFrame(
        {
            "policy_id": policies * 2,
            "zone": ["Z1"] * 5 + ["Z2"] * 5,
            "value": list(TRUE) + list(-TRUE),
            "run_id": "r",  # extra columns (a store frame) are ignored
        }
    )
    rows = []
    for zone, values in (("Z1", TRUE), ("Z2", -TRUE)):
        for p, v in zip(policies, values, strict=True):
            rows.append((p, zone, "GK", v))  # perfect
            rows.append((p, zone, "SNIP*", -v))  # reversed
    rows.append(("p9", "Z1", "GK", 100.0))  # no truth: ignored
    scores = pd.DataFrame(rows, columns=["policy_id", "zone", "method", "score"])

    out = ranking_metrics(scores, truth, ks=(1, 5))
    assert list(out.columns) == ["zone", "method", "spearman", "regret@1", "regret@5", "n_policies"]
    assert list(zip(out["zone"], out["method"], strict=True)) == [
        ("Z1", "GK"),
        ("Z1", "SNIP*"),
        ("Z2", "GK"),
        ("Z2", "SNIP*"),
    ]
    assert list(out["spearman"]) == pytest.approx([1, -1, 1, -1])
    assert list(out["regret@1"]) == pytest.approx([0, 1, 0, 1])
    assert list(out["regret@5"]) == pytest.approx([0, 0, 0, 0])
    assert list(out["n_policies"]) == [5, 5, 5, 5]

    out = ranking_metrics(scores, truth, ks=(2,))
    assert list(out.columns) == ["zone", "method", "spearman", "regret@2", "n_policies"]
    assert out["regret@2"].iloc[1] == pytest.approx((-1 - -8) / 9)  # Z1 reversed: best kept is -8


@pytest.mark.parametrize(
    ("scores", "truth", "match"),
    [
        (
            pd.DataFrame({"policy_id": ["a"], "zone": ["Z"], "score": [1.0]}),
            pd.DataFrame({"policy_id": ["a"], "zone": ["Z"], "value": [1.0]}),
            r"scores lacks columns \['method'\]",
        ),
        (
            pd.DataFrame({"policy_id": ["a"], "zone": ["Z"], "method": ["GK"], "score": [1.0]}),
            pd.DataFrame({"policy_id": ["a", "a"], "zone": ["Z", "Z"], "value": [1.0, 2.0]}),
            "truth has more than one row",
        ),
        (
            pd.DataFrame({"policy_id": ["a", "a"], "zone": ["Z", "Z"], "method": ["GK"] * 2, "score": [1.0, 2.0]}),
            pd.DataFrame({"policy_id": ["a"], "zone": ["Z"], "value": [1.0]}),
            "scores has more than one row",
        ),
    ],
)
def test_ranking_metrics_rejects_bad_tables(scores, truth, match):
    with pytest.raises(ValueError, match=match):
        ranking_metrics(scores, truth)


@pytest.mark.slow
def test_ppo_check_runs_every_learner_next_to_the_references(tmp_path, monkeypatch):
    """The single-zone PPO diagnostic on one day: every learner controls its zone (their actions are theirs,
    not the bounds), the fixed 0.1 reference uses less reheat than the default, one curve point per episode; SB3
    writes no log folder into the temporary directory."""
    import tempfile

    from bsel.buildings import get_building
    from bsel.experiments.ppo_check import single_zone_check

    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    check = single_zone_check(get_building("A"), "Perimeter_bot_ZN_3", "01-03", 1, 2)
    assert not list(tmp_path.glob("SB3-*"))
    refs, learners = check.references, check.learners
    assert refs["fixed 0.1"]["reheat_kwh"] < refs["default"]["reheat_kwh"]
    assert refs["default"]["mean_action"] == pytest.approx(0.3) and refs["fixed 0.1"]["mean_action"] == pytest.approx(
        0.1
    )
    for name in ("bsel", "bsel-clip", "sb3"):
        assert 0.15 < learners[name]["mean_action"] < 0.5, (name, learners[name])  # near its initial 0.3
    assert check.curves.groupby("learner").size().to_dict() == {"bsel": 2, "bsel-clip": 2, "sb3": 2}
    with pytest.raises(ValueError, match="not a VAV zone"):
        single_zone_check(get_building("A"), "Attic", "01-03", 1, 1)
