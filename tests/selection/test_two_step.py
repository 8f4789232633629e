"""Two-step selection with an injected scorer of known scores, seeding, the zone filter, JSON, rank_all."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import torch

from bsel.logs import LogTable, UnknownZoneError, load_logs, to_arrays
from bsel.policies import PolicyLibrary
from bsel.selection import SELECTION_FORMAT, Selection, SelectionConfig, rank_all, select, select_zone
from tests.factories import GROUPED, SELECTION_ZONES, make_library

torch.set_num_threads(1)
SAMPLE = Path(__file__).resolve().parents[2] / "sample_logs" / "B_Denver_jan.csv"
STAMP = dict(building="B_Denver", created_utc="2026-01-01T00:00:00Z", code_version="bsel test")


def build_logs(zones=SELECTION_ZONES, start="2017-01-02", days=2) -> LogTable:
    """Two days of two zones of the bundled B_Denver sample (HVAC on from Monday morning)."""
    frame = load_logs(SAMPLE).frame
    t0 = pd.Timestamp(start)
    keep = frame["zone"].isin(zones) & (frame["timestamp"] >= t0) & (frame["timestamp"] < t0 + pd.Timedelta(days=days))
    return LogTable.from_frame(frame.loc[keep].reset_index(drop=True), source="B_Denver_jan.csv (slice)")


class KnownScorer:
    """Scores from a table ``{method: {policy_id: score}}``; records every call."""

    def __init__(self, table):
        self.table = table
        self.calls = []

    def __call__(self, method, bank, data, *, reward, random_state, n_bootstrap, **options):
        self.calls.append(
            dict(method=method, ids=list(bank.ids), zone=data.zone, rows=len(data), data=data, options=options)
        )
        scores = np.array([self.table[method][pid] for pid in bank.ids], dtype=float)
        diag = pd.DataFrame(
            {
                "policy_index": np.arange(len(bank)),
                "rows_used": len(data),
                "ess": np.linspace(1.0, 2.0, len(bank)),
                "coverage": 0.5,
                "ci_low": scores - 1.0,
                "ci_high": np.nan,  # NaN must be written as null
            }
        )
        return SimpleNamespace(method=method, scores=scores, diagnostics=diag, info={"note": "known", "h": 0.3})


# step-3 method: group 1 has the best mean (-1.375); group 0 holds the single best policy (5) but a poor mean.
# step-5 method ranks group 1 as p0 > p2 > p1 > p3 (its step-3 favourite, p3, comes last).
KNOWN = {
    "gk": {
        **{f"g0_p{j}": v for j, v in enumerate([-10.0, -10.0, -10.0, 5.0])},
        **{f"g1_p{j}": v for j, v in enumerate([-1.0, -2.0, -3.0, 0.5])},
        **{f"g2_p{j}": -5.0 for j in range(4)},
    },
    "snip": {
        **{f"g0_p{j}": 100.0 for j in range(4)},
        **{f"g1_p{j}": v for j, v in enumerate([3.0, 1.0, 2.0, 0.0])},
        **{f"g2_p{j}": 100.0 for j in range(4)},
    },
}


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> PolicyLibrary:
    return make_library(tmp_path_factory.mktemp("lib"), **GROUPED)


@pytest.fixture(scope="module")
def logs() -> LogTable:
    return build_logs()


def test_two_step_picks_best_member_of_top_cluster(library, logs):
    scorer = KnownScorer(KNOWN)
    config = SelectionConfig(top_k=5, k_clusters=None, seed=0)
    zs = select_zone(library, logs, "Core_mid", config, scorer=scorer)
    assert zs.n_clusters == 3 and zs.clustering_summary["k_source"] == "elbow"
    assert zs.cluster_sizes == [4, 4, 4]
    assert zs.cluster == 1  # group 1 (clusters are numbered by their lowest member)
    assert zs.cluster_scores == pytest.approx([-6.25, -1.375, -5.0])
    assert zs.policy_id == "g1_p0" and zs.policy_index == 4
    assert [r.policy_id for r in zs.top_k] == ["g1_p0", "g1_p2", "g1_p1", "g1_p3"]  # fewer members than top_k
    assert [r.rank for r in zs.top_k] == [1, 2, 3, 4]
    assert zs.top_k[0].score == 3.0 and zs.top_k[0].ci_low == 2.0 and np.isnan(zs.top_k[0].ci_high)
    # step 3 scored the representatives (all members here) with the step-3 method, step 5 the top cluster with the
    # step-5 method
    step3, step5 = scorer.calls
    assert step3["method"] == "gk" and sorted(step3["ids"]) == sorted(KNOWN["gk"])
    assert step3["options"] == {"bandwidth": 0.3}
    assert step5["method"] == "snip" and sorted(step5["ids"]) == [f"g1_p{j}" for j in range(4)]
    # the representative list starts each cluster with its member nearest the centroid
    clus = zs.clustering
    for c in range(3):
        members = clus.members(c)
        d = np.linalg.norm(clus.features[members] - clus.centroids[c], axis=1)
        first = zs.representative_clusters.index(c)
        assert zs.representative_indices[first] == members[int(np.argmin(d))]
    assert zs.diagnostics["rows_used"] + zs.diagnostics["rows_excluded_hvac_off"] == 192
    assert zs.diagnostics["rows_used"] == len(to_arrays(logs, "Core_mid"))
    assert zs.diagnostics["logged_action_distinct"] == 1 and zs.diagnostics["warnings"]  # near-deterministic logs
    assert zs.diagnostics["step5_info"] == {"note": "known", "h": 0.3}
    # the features: m = 10 states, the last the zone's first logged state
    assert len(zs.feature_states) == 10
    first = logs.zone_frame("Core_mid").iloc[0]
    assert zs.feature_states[-1] == pytest.approx(first[list(library.info["state_names"])].astype(float).tolist())
    assert clus.features.shape == (12, 10)
    assert zs.to_dict()["clustering"]["labels"] == clus.labels.tolist()


def test_few_representatives_and_override(library, logs):
    scorer = KnownScorer(KNOWN)
    config = SelectionConfig(n_representatives=2, k_clusters=2, seed=1)
    zs = select_zone(library, logs, "Core_mid", config, scorer=scorer)
    assert zs.n_clusters == 2 and zs.clustering_summary["k_source"] == "override"
    counts = np.bincount(zs.representative_clusters)
    assert list(counts) == [2, 2] and len(set(zs.representatives)) == 4
    assert len(scorer.calls[0]["ids"]) == 4
    top_members = [i for i, lab in enumerate(zs.clustering.labels) if lab == zs.cluster]
    assert sorted(scorer.calls[1]["ids"]) == sorted(library.ids[i] for i in top_members)


def test_same_seed_same_selection(library, logs):
    config = SelectionConfig(n_representatives=2, seed=7)
    a = select(library, logs, config, scorer=KnownScorer(KNOWN), **STAMP)
    b = select(library, logs, config, scorer=KnownScorer(KNOWN), **STAMP)
    assert a.to_json() == b.to_json()
    np.testing.assert_array_equal(a.zones["Core_mid"].clustering.features, b.zones["Core_mid"].clustering.features)
    # a zone's selection does not depend on which other zones are selected
    one = select(library, logs, config, zones=["Perimeter_bot_ZN_1"], scorer=KnownScorer(KNOWN), **STAMP)
    assert one.zones["Perimeter_bot_ZN_1"].to_dict() == a.zones["Perimeter_bot_ZN_1"].to_dict()


def test_zone_filter_really_filters(library, logs):
    scorer = KnownScorer(KNOWN)
    seen = []
    sel = select(
        library,
        logs,
        SelectionConfig(),
        zones="Perimeter_bot_ZN_1",
        progress=lambda done, total, msg: seen.append((done, total, msg)),
        scorer=scorer,
        **STAMP,
    )
    assert list(sel.zones) == ["Perimeter_bot_ZN_1"]
    assert seen == [(0, 1, "zone Perimeter_bot_ZN_1"), (1, 1, "done")]
    want = to_arrays(logs, "Perimeter_bot_ZN_1")
    other = to_arrays(logs, "Core_mid")
    assert not np.array_equal(want.states, other.states)
    for call in scorer.calls:
        assert call["zone"] == "Perimeter_bot_ZN_1"
        np.testing.assert_array_equal(call["data"].states, want.states)
        np.testing.assert_array_equal(call["data"].reheat_kwh, want.reheat_kwh)
    # the features' last state is this zone's own first logged state
    first = logs.zone_frame("Perimeter_bot_ZN_1").iloc[0]
    assert sel.zones["Perimeter_bot_ZN_1"].feature_states[-1][4] == pytest.approx(first["zone_temp_c"])
    with pytest.raises(UnknownZoneError, match="Core_top"):
        select(library, logs, SelectionConfig(), zones=["Core_top"], scorer=scorer, **STAMP)
    # HVAC-off rows are excluded by default and kept on request
    full = select(library, logs, SelectionConfig(include_hvac_off=True), zones=["Core_mid"], scorer=scorer, **STAMP)
    assert full.zones["Core_mid"].diagnostics["rows_used"] == 192
    assert full.zones["Core_mid"].diagnostics["rows_excluded_hvac_off"] == 0


def test_selection_json_round_trip(library, logs, tmp_path):
    config = SelectionConfig(n_bootstrap=50, step3_options={"x": 1})
    sel = select(library, logs, config, scorer=KnownScorer(KNOWN), **STAMP)
    path = tmp_path / "selection.json"
    text = sel.to_json(path)
    data = json.loads(path.read_text())  # strict JSON (NaN written as null)
    assert "NaN" not in text
    top = [
        "format",
        "building",
        "created_utc",
        "code_version",
        "logs",
        "library",
        "options",
        "building_fingerprint",
        "zones",
    ]
    assert list(data) == top
    assert data["format"] == SELECTION_FORMAT and data["building"] == "B_Denver"
    span = {"start": "2017-01-02 00:00", "end": "2017-01-03 23:45"}
    assert data["logs"] == {"source": "B_Denver_jan.csv (slice)", **span, "rows": 384}
    assert data["library"] == {"name": library.directory.name, "n_policies": 12, "digest": library.digest}
    assert str(library.directory) not in json.dumps(data)  # no server paths in a selection
    assert data["options"] == config.to_dict()
    zone = data["zones"]["Core_mid"]
    for key in ("policy_id", "policy_index", "cluster", "n_clusters", "cluster_sizes", "representatives",
                "cluster_scores", "top_k", "diagnostics"):  # fmt: skip
        assert key in zone
    entry = {"policy_id", "policy_index", "score", "rank", "ess", "coverage", "ci_low", "ci_high"}
    assert set(zone["top_k"][0]) >= entry
    assert zone["top_k"][0]["ci_high"] is None
    assert {"rows_used", "rows_excluded_hvac_off"} <= set(zone["diagnostics"])
    # long lists (labels of a 480-policy library) are kept whole
    big = dataclasses.replace(sel.zones["Core_mid"], clustering_summary={"labels": list(range(500))})
    assert big.to_dict()["clustering"]["labels"] == list(range(500))
    back = Selection.from_json(path)
    assert back.to_dict() == sel.to_dict()
    assert Selection.from_json(text).to_json() == text
    assert back.config == sel.config and back.assignment() == sel.assignment()
    assert list(back.table()["zone"]) == list(SELECTION_ZONES)
    with pytest.raises(ValueError, match="bsel-selection/1"):
        Selection.from_dict({**data, "format": "other"})
    with pytest.raises(ValueError, match="unknown selection options"):
        Selection.from_dict({**data, "options": {**data["options"], "bogus": 1}})


def test_rank_all(library, logs):
    scorer = KnownScorer(KNOWN)
    df = rank_all(library, logs, "gk", SelectionConfig(), zones=["Core_mid"], scorer=scorer)
    assert list(df.columns[:5]) == ["zone", "policy_index", "policy_id", "score", "rank"]
    assert len(df) == 12 and set(df["zone"]) == {"Core_mid"}
    assert df["policy_id"].iloc[0] == "g0_p3" and list(df["rank"]) == list(range(1, 13))
    assert np.all(np.diff(df["score"].to_numpy()) <= 0)
    assert set(df.loc[df["policy_id"].str.startswith("g1"), "diversity_weight"]) == {1.0}
    assert scorer.calls[0]["options"] == {"bandwidth": 0.3} and len(scorer.calls[0]["ids"]) == 12
    both = rank_all(library, logs, "snip", SelectionConfig(), scorer=scorer)
    assert list(both["zone"].unique()) == list(SELECTION_ZONES) and len(both) == 24


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"step3_method": "bogus"}, "step3_method must be one of"),
        ({"reward": "cooling"}, "unknown objective"),
        ({"top_k": 0}, "top_k must be an integer >= 1"),
        ({"k_clusters": 0}, "k_clusters must be None or an integer >= 1"),
        ({"k_min": 5, "k_max": 3}, "must not exceed"),
        ({"bandwidth": 0.0}, "bandwidth must be > 0"),
        ({"elbow_on": "log"}, "elbow_on must be"),
        ({"step5_options": [1]}, "must be a mapping"),
        ({"anchor": 0.05}, r"anchor must be a minimum fraction in \[0.1, 1.0\]"),
        ({"anchor": True}, "anchor must be a minimum fraction"),
    ],
)
def test_config_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SelectionConfig(**kwargs)


def test_config_is_frozen_and_hashable():
    c = SelectionConfig(step5_options={"clip": 0.2})
    with pytest.raises(AttributeError):
        c.seed = 3  # type: ignore[misc]
    assert hash(c) == hash(SelectionConfig(step5_options={"clip": 0.2}))
    assert SelectionConfig.from_dict(c.to_dict()) == c
    assert c.options_for(5) == {"clip": 0.2} and c.options_for(3) == {"bandwidth": 0.3}


def test_with_real_estimators(library, logs):
    config = SelectionConfig(n_bootstrap=20, n_representatives=2, seed=3)
    a = select(library, logs, config, **STAMP)
    b = select(library, logs, config, **STAMP)
    assert a.to_json() == b.to_json()
    for zs in a.zones.values():
        assert zs.policy_id in library.ids and zs.top_k[0].rank == 1
        assert zs.top_k[0].score == max(r.score for r in zs.top_k)
    df = rank_all(library, logs, "gk", config, zones=["Core_mid"])
    assert len(df) == 12 and df["score"].notna().all()


def test_estimator_options_have_one_home():
    c = SelectionConfig(step3_method="gk", step5_method="gk", step3_options={"behaviour": "thesis"}, bandwidth=0.2)
    assert c.options_for(3) == {"bandwidth": 0.2, "behaviour": "thesis"}
    assert c.options_for(5) == {"bandwidth": 0.2}
    assert c.method_options("gk") == {"bandwidth": 0.2, "behaviour": "thesis"}
    assert c.method_options("snip") == {}
    d = SelectionConfig(step5_options={"clip_eps": 0.1})
    assert d.method_options("snip") == {"clip_eps": 0.1} and d.method_options("ipw") == {}


def test_rank_all_several_methods_equal_one_call_each(library, logs):
    """Several methods at once (the estimators share their work) give exactly the rows of one call per method;
    method aliases are canonical names in the table."""
    config = SelectionConfig(n_bootstrap=10, step5_options={"clip_eps": 0.1})
    methods = ["GK", "snip*", "ipw"]
    together = rank_all(library, logs, methods, config, zones=["Perimeter_bot_ZN_1"])
    assert list(dict.fromkeys(together["method"])) == ["gk", "snip", "ipw"]
    alone = pd.concat(
        [rank_all(library, logs, m, config, zones=["Perimeter_bot_ZN_1"]) for m in methods], ignore_index=True
    )
    pd.testing.assert_frame_equal(together, alone)
    for _, part in together.groupby("method"):
        assert sorted(part["rank"]) == list(range(1, len(library) + 1))
    with pytest.raises(ValueError, match="unknown OPE method"):
        rank_all(library, logs, ["gk", "bogus"], config)


def test_evidence_flags_a_tie_break_and_thin_support(library, logs):
    """Scores that cannot tell the candidates apart make the pick a tie-break: the zone's evidence is weak."""
    tied = {"gk": dict.fromkeys(KNOWN["gk"], -1.0), "snip": dict.fromkeys(KNOWN["snip"], 2.0)}
    zs = select_zone(library, logs, "Core_mid", SelectionConfig(seed=0), scorer=KnownScorer(tied))
    assert zs.diagnostics["evidence"] == "weak"
    reasons = " ".join(zs.diagnostics["evidence_reasons"])
    assert "every cluster the same score" in reasons and "every candidate the same score" in reasons
    good = select_zone(library, logs, "Core_mid", SelectionConfig(seed=0), scorer=KnownScorer(KNOWN))
    assert not any("tie-break" in r for r in good.diagnostics["evidence_reasons"])


def test_auto_step5_method_follows_the_logs_exploration(library):
    """Step-5 method "auto" (the default): SNIP* on a zone logged by the building's own controller, SNIPW on a zone
    whose logged minimum fraction explores a band of +-0.1; each zone records the method it used and the rule."""
    from bsel.selection.config import AUTO_METHOD, EXPLORING_BAND, auto_step5_method, exploration_band

    assert SelectionConfig().step5_method == AUTO_METHOD
    assert exploration_band(0.1 / np.sqrt(3)) == pytest.approx(0.1)
    assert auto_step5_method(0.0, 1) == "snip" and auto_step5_method(0.2, 2) == "snip"  # a two-valued controller
    assert auto_step5_method(EXPLORING_BAND / np.sqrt(3) * 1.01, 500) == "snipw"
    assert auto_step5_method(EXPLORING_BAND / np.sqrt(3) * 0.99, 500) == "snip"
    frame = build_logs().frame.copy()
    rows = frame["zone"] == "Perimeter_bot_ZN_1"
    rng = np.random.default_rng(0)
    frame.loc[rows, "action"] = np.clip(frame.loc[rows, "action"] + rng.uniform(-0.1, 0.1, int(rows.sum())), 0.1, 1)
    logs = LogTable.from_frame(frame, source="explored")
    known = {**KNOWN, "snipw": {pid: -v for pid, v in KNOWN["snip"].items()}}  # the opposite order within g1
    scorer = KnownScorer(known)
    own = select_zone(library, logs, "Core_mid", SelectionConfig(seed=0), scorer=scorer)
    explored = select_zone(library, logs, "Perimeter_bot_ZN_1", SelectionConfig(seed=0), scorer=scorer)
    assert [c["method"] for c in scorer.calls] == ["gk", "snip", "gk", "snipw"]
    assert own.diagnostics["step5_method"] == "snip" and explored.diagnostics["step5_method"] == "snipw"
    assert explored.diagnostics["step5_rule"].startswith("auto: SNIPW when")
    assert own.policy_id == "g1_p0" and explored.policy_id == "g1_p3"  # each zone's pick is its method's best
    snip_only = SelectionConfig(seed=0, step5_method="snip")
    fixed = select_zone(library, logs, "Perimeter_bot_ZN_1", snip_only, scorer=scorer)
    assert fixed.diagnostics["step5_method"] == "snip" and "step5_rule" not in fixed.diagnostics


@pytest.mark.parametrize("anchor", [0.21, 0.89])
def test_an_anchor_picks_the_policy_acting_most_like_it(library, logs, anchor):
    """With an anchor, every policy of the library is ranked by the mean distance of its actions from the anchor
    on the zone's logged steps (the OPE scorer is used for step 3 only), and the file records it."""
    from bsel.selection.evidence import anchor_distances

    scorer = KnownScorer(KNOWN)
    config = SelectionConfig(top_k=12, seed=0, anchor=anchor)
    zs = select_zone(library, logs, "Core_mid", config, scorer=scorer)
    data = to_arrays(logs, "Core_mid")
    with torch.no_grad():
        actions = library.bank.deterministic_action(torch.as_tensor(data.states, dtype=torch.float32)).numpy()
    distance = np.abs(actions.astype(np.float64) - anchor).mean(1)
    np.testing.assert_allclose(anchor_distances(library.bank, data.states, anchor), distance, rtol=1e-12)
    assert [r.policy_index for r in zs.top_k] == list(np.argsort(distance, kind="stable"))
    assert zs.policy_id.startswith("g0" if anchor < 0.5 else "g2")  # the groups act near 0.21 and 0.89
    assert zs.diagnostics["step5_method"] == "anchor" and zs.diagnostics["anchor"] == anchor
    assert zs.diagnostics["anchor_distance"] == pytest.approx(distance.min())
    assert zs.cluster == int(zs.clustering.labels[zs.policy_index])
    assert [c["method"] for c in scorer.calls] == ["gk"]
    # an anchor no policy comes near is weak evidence, said in words
    far = select_zone(library, logs, "Core_mid", dataclasses.replace(config, anchor=0.1), scorer=scorer)
    assert far.diagnostics["anchor_distance"] > 0.02
    assert far.diagnostics["evidence"] == "weak"
    assert "holds no policy like it" in far.diagnostics["evidence_reasons"][0]
    again = Selection.from_dict(select(library, logs, config, **STAMP).to_dict())
    assert again.config.anchor == anchor
