"""Library format: save/load round trip, manifest rewrite, errors that name the file."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pandas as pd
import pytest
import torch

from bsel.policies import LibraryError, PolicyLibrary, ZonePolicy, save_run
from bsel.policies.library import MANIFEST_COLUMNS

torch.set_num_threads(1)
ZONES = ("Core_ZN", "Perimeter_ZN_1", "Perimeter_ZN_2")


def _policies(seed: int, n: int = 3) -> list[ZonePolicy]:
    g = torch.Generator().manual_seed(seed)
    out = []
    for i in range(n):
        pol = ZonePolicy(generator=g)
        with torch.no_grad():
            pol.actor[4].weight.mul_(50.0)
            pol.log_std.fill_(-0.1 * i)
            pol.set_obs_stats(np.arange(6.0) + seed, np.arange(1.0, 7.0))
        out.append(pol)
    return out


def _rows(weight: float, seed: int, n: int = 3) -> list[dict]:
    return [
        dict(
            zone=ZONES[i],
            variant="base",
            diversity_weight=weight,
            seed=seed,
            episodes=5,
            final_return=-10.0 - i,
        )
        for i in range(n)
    ]


def _states(seed: int, n: int = 3, s: int = 20) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, s, 6)).astype(np.float32)


@pytest.fixture
def library(tmp_path):
    pols_a, pols_b = _policies(0), _policies(1)
    save_run(
        tmp_path,
        "w0_s0",
        pols_a,
        _rows(0.0, 0),
        _states(0),
        command="bsel train --weight 0",
        git_commit="abc",
    )
    save_run(
        tmp_path,
        "w1_s0",
        pols_b,
        _rows(1.0, 0),
        _states(1),
        command="bsel train --weight 1",
        git_commit="abc",
    )
    return tmp_path, pols_a + pols_b


def test_round_trip_reproduces_actions_exactly(library):
    path, pols = library
    lib = PolicyLibrary.load(path)
    assert len(lib) == 6 and len(lib.bank) == 6
    assert lib.ids == ["w0_s0/0", "w0_s0/1", "w0_s0/2", "w1_s0/0", "w1_s0/1", "w1_s0/2"]
    assert list(lib.manifest.columns[: len(MANIFEST_COLUMNS)]) == list(MANIFEST_COLUMNS)
    assert lib.manifest["source_hvac_kwh"].isna().all()
    obs = torch.as_tensor(_states(5, 1, 50)[0])
    with torch.no_grad():
        for i, pol in enumerate(pols):
            assert torch.equal(lib.policy(i).act(obs), pol.act(obs))
            for k, v in pol.state_dict().items():
                assert torch.equal(lib.policy(i).state_dict()[k], v)
    np.testing.assert_array_equal(lib.visited_states(4), _states(1)[1])
    assert lib.visited_states().shape == (6, 20, 6)
    assert lib.visited_states([0, 5]).shape == (2, 20, 6)
    info = json.loads((path / "library.json").read_text())
    assert info["runs"]["w1_s0"]["command"] == "bsel train --weight 1"
    assert info["state_names"][0] == "outdoor_temp_c" and info["action"]["low"] == 0.1


def test_pooled_states_seeded(library):
    lib = PolicyLibrary.load(library[0])
    a, b = lib.pooled_states(9, seed=3), lib.pooled_states(9, seed=3)
    assert a.shape == (9, 6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, lib.pooled_states(9, seed=4))
    pool = lib.visited_states().reshape(-1, 6)
    assert all((pool == row).all(1).any() for row in a)


def test_filter_and_summary(library):
    lib = PolicyLibrary.load(library[0])
    np.testing.assert_array_equal(lib.filter(zone="Core_ZN"), [0, 3])
    np.testing.assert_array_equal(lib.filter(zone="Core_ZN", diversity_weight=1.0), [3])
    np.testing.assert_array_equal(lib.filter(zone=["Core_ZN", "Perimeter_ZN_2"], diversity_weight=0.0), [0, 2])
    np.testing.assert_array_equal(lib.filter(final_return=lambda s: s < -11.5), [2, 5])
    with pytest.raises(KeyError, match="no column 'colour'"):
        lib.filter(colour="red")
    s = lib.summary()
    assert s["n_policies"] == 6 and s["n_runs"] == 2 and s["diversity_weights"] == [0.0, 1.0]
    assert s["policies_per_zone"] == {z: 2 for z in ZONES}


def test_rewriting_a_run_replaces_its_rows(library):
    path, _ = library
    new = _policies(7, n=2)
    save_run(path, "w0_s0", new, _rows(0.0, 0, n=2), _states(7, n=2))
    lib = PolicyLibrary.load(path)
    assert len(lib) == 5
    assert lib.manifest["policy_id"].is_unique
    assert (lib.manifest["run_id"] == "w0_s0").sum() == 2
    obs = torch.zeros(4, 6)
    i = lib.ids.index("w0_s0/1")
    assert torch.equal(lib.policy(i).act(obs), new[1].act(obs))
    assert not list(path.rglob("*.tmp"))


def test_invalid_inputs(tmp_path):
    pols = _policies(0, n=2)
    with pytest.raises(ValueError, match="run_id"):
        save_run(tmp_path, "../evil", pols, _rows(0.0, 0, 2), _states(0, 2))
    with pytest.raises(ValueError, match="metadata rows"):
        save_run(tmp_path, "r", pols, _rows(0.0, 0, 1), _states(0, 2))
    with pytest.raises(ValueError, match="visited_states"):
        save_run(tmp_path, "r", pols, _rows(0.0, 0, 2), _states(0, 2)[:, :, :5])
    with pytest.raises(ValueError, match="lacks"):
        save_run(tmp_path, "r", pols, [{"zone": "a"}, {"zone": "b"}], _states(0, 2))
    save_run(
        tmp_path,
        "r1",
        pols,
        [dict(r, policy_id=f"p{i}") for i, r in enumerate(_rows(0.0, 0, 2))],
        _states(0, 2),
    )
    with pytest.raises(LibraryError, match="already in"):
        save_run(
            tmp_path,
            "r2",
            pols,
            [dict(r, policy_id=f"p{i}") for i, r in enumerate(_rows(0.0, 0, 2))],
            _states(0, 2),
        )


def test_corrupt_weights_file_is_named(library):
    path, _ = library
    f = path / "weights" / "w1_s0.safetensors"
    f.write_bytes(f.read_bytes()[:100])
    with pytest.raises(LibraryError, match="w1_s0.safetensors"):
        PolicyLibrary.load(path)


def test_missing_files_are_named(library):
    path, _ = library
    (path / "weights" / "w0_s0.safetensors").unlink()
    with pytest.raises(LibraryError, match=r"missing: .*w0_s0.safetensors"):
        PolicyLibrary.load(path)
    with pytest.raises(LibraryError, match="library directory missing"):
        PolicyLibrary.load(path / "nope")


def test_manifest_row_pointing_to_missing_tensor(library):
    path, _ = library
    m = pd.read_csv(path / "manifest.csv")
    m.loc[1, "index_in_file"] = 9
    m.to_csv(path / "manifest.csv", index=False)
    with pytest.raises(LibraryError, match=r"index 9 of .*w0_s0.safetensors, which holds 3"):
        PolicyLibrary.load(path)


def test_missing_states_file_is_named(library):
    path, _ = library
    (path / "states" / "w0_s0.safetensors").unlink()
    lib = PolicyLibrary.load(path)  # states load lazily
    with pytest.raises(LibraryError, match="states/w0_s0.safetensors"):
        lib.visited_states(0)


def test_bad_version_and_json(library):
    path, _ = library
    info = json.loads((path / "library.json").read_text())
    info["format_version"] = 99
    (path / "library.json").write_text(json.dumps(info))
    with pytest.raises(LibraryError, match="format_version 99"):
        PolicyLibrary.load(path)
    (path / "library.json").write_text("{not json")
    with pytest.raises(LibraryError, match="library.json"):
        PolicyLibrary.load(path)


def test_policy_digests_address_the_weights(library, tmp_path_factory):
    """Digests: 16 hex digits per policy, stable across loads and pickling, equal for equal weights whatever the
    id or position, different when the weights of an id change (a retrained library)."""
    path, pols = library
    lib = PolicyLibrary.load(path)
    digests = lib.policy_digests
    assert isinstance(digests, tuple) and len(digests) == len(lib) == len(set(digests))
    assert all(len(d) == 16 and int(d, 16) >= 0 for d in digests)
    assert lib.policy_digests is digests  # computed once
    assert PolicyLibrary.load(path).policy_digests == digests
    assert pickle.loads(pickle.dumps(lib)).policy_digests == digests

    other = tmp_path_factory.mktemp("same_weights")  # the same weights under other ids, in another order
    save_run(other, "copy", pols[::-1], _rows(0.5, 9) + _rows(0.5, 9), _states(0, n=6))
    assert PolicyLibrary.load(other).policy_digests == digests[::-1]

    # retrained: run w1_s0 rewritten with new weights keeps its ids and changes its digests
    save_run(path, "w1_s0", _policies(7), _rows(1.0, 0), _states(1))
    retrained = PolicyLibrary.load(path)
    assert retrained.ids == lib.ids
    assert retrained.policy_digests[:3] == digests[:3] and not set(retrained.policy_digests[3:]) & set(digests)

    # one float of one policy changes that policy's digest only
    nudged = _policies(0)
    with torch.no_grad():
        nudged[1].obs_var[0] += 1e-3
    save_run(path, "w0_s0", nudged, _rows(0.0, 0), _states(0))  # the rewritten run's rows move to the end
    after = PolicyLibrary.load(path)
    before = dict(zip(retrained.ids, retrained.policy_digests, strict=True))
    changed = sorted(i for i, d in zip(after.ids, after.policy_digests, strict=True) if before[i] != d)
    assert changed == ["w0_s0/1"]
