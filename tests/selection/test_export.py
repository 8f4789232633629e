"""Export: the zip's ONNX models run in a fresh process without bsel and reproduce the policies' actions."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest
import torch

from bsel.selection import EXPORT_FORMAT, Selection, SelectionConfig, export_selection, select
from bsel.selection.export import export_plan
from bsel.spaces import STATE_NAMES, STATE_UNITS
from tests.factories import GROUPED, make_library
from tests.selection.test_two_step import KNOWN, STAMP, KnownScorer, build_logs

# Runs in a fresh interpreter: only the standard library, numpy and onnxruntime.
_CHILD = textwrap.dedent(
    """
    import json, sys, zipfile
    import numpy as np
    import onnxruntime as ort

    zip_path, states_path, out_path = sys.argv[1:4]
    obs = np.load(states_path)
    out = {}
    with zipfile.ZipFile(zip_path) as zf:
        manifest = json.loads(zf.read("manifest.json"))
        for zone, entry in manifest["zones"].items():
            sess = ort.InferenceSession(zf.read(entry["file"]), providers=["CPUExecutionProvider"])
            (name,) = [o.name for o in sess.get_outputs()]
            action = sess.run([name], {sess.get_inputs()[0].name: obs})[0]
            assert action.shape == (obs.shape[0], 1), action.shape
            out[zone] = action[:, 0]
    assert not any(m == "bsel" or m.startswith(("bsel.", "torch")) for m in sys.modules), "imported bsel/torch"
    np.savez(out_path, **out)
    """
)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    library = make_library(tmp_path_factory.mktemp("lib"), **GROUPED)
    logs = build_logs()
    config = SelectionConfig(n_representatives=2, seed=2)
    sel = select(library, logs, config, scorer=KnownScorer(KNOWN), **STAMP)
    return library, sel


def _states(n: int = 300) -> np.ndarray:
    rng = np.random.default_rng(5)
    low = np.array([-25.0, 0.0, 0.0, 5.0, 14.0, 0.0])
    high = np.array([15.0, 1000.0, 23.0, 80.0, 28.0, 1.0])
    obs = rng.uniform(low, high, size=(n, 6))
    obs[:5] = [[-400.0, 1e5, 0, 0, -50, 0]] * 5  # far outside the normalisation range: clipped inputs
    return obs.astype(np.float32)


def test_export_runs_in_fresh_process_and_matches_policies(setup, tmp_path):
    library, sel = setup
    out = export_selection(
        sel.to_json(), library, tmp_path / "export.zip", created_utc="2026-01-02T00:00:00Z", allow_unvalidated=True
    )
    assert out.is_file()
    obs = _states()
    np.save(tmp_path / "obs.npy", obs)
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(out), str(tmp_path / "obs.npy"), str(tmp_path / "act.npz")],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    got = np.load(tmp_path / "act.npz")
    assert sorted(got.files) == sorted(sel.zones)
    with torch.no_grad():
        want = library.bank.deterministic_action(obs).numpy()
    for zone, zs in sel.zones.items():
        np.testing.assert_allclose(got[zone], want[zs.policy_index], atol=1e-5, rtol=0)
        assert np.all((got[zone] >= 0.1) & (got[zone] <= 1.0))


def test_export_manifest_and_readme(setup, tmp_path):
    library, sel = setup
    path = tmp_path / "sel.json"
    sel.to_json(path)
    out = export_selection(
        path, library, tmp_path / "one.zip", zones=["Core_mid"], code_version="bsel x", allow_unvalidated=True
    )
    with zipfile.ZipFile(out) as zf:
        names = set(zf.namelist())
        manifest = json.loads(zf.read("manifest.json"))
        readme = zf.read("README.txt").decode()
        inner = json.loads(zf.read("selection.json"))
    assert names == {"manifest.json", "README.txt", "selection.json", "policies/Core_mid.onnx"}
    assert manifest["format"] == EXPORT_FORMAT and manifest["code_version"] == "bsel x"
    assert manifest["state_names"] == list(STATE_NAMES) and manifest["state_units"] == STATE_UNITS
    assert manifest["action"]["low"] == 0.1 and manifest["action"]["high"] == 1.0
    assert manifest["method_pair"] == {"step3": "gk", "step5": "auto"}  # per zone: the method it used
    assert manifest["zones"]["Core_mid"]["step5_method"] == sel.zones["Core_mid"].diagnostics["step5_method"]
    assert manifest["zones"]["Core_mid"]["step5_method"] in ("snip", "snipw")
    assert manifest["options"] == sel.config.to_dict() and inner == sel.to_dict()
    entry = manifest["zones"]["Core_mid"]
    zs = sel.zones["Core_mid"]
    assert entry["policy_id"] == zs.policy_id and entry["file"] == "policies/Core_mid.onnx"
    assert entry["score"] == zs.top_k[0].score and len(entry["top_k"]) == len(zs.top_k)
    pol = library.policy(zs.policy_index)
    assert entry["obs_mean"] == pytest.approx(pol.obs_mean.tolist())
    assert entry["obs_var"] == pytest.approx(pol.obs_var.tolist())
    assert entry["check_max_abs_diff"] <= 1e-5
    assert "onnxruntime" in readme and "Core_mid" in readme and "zone_temp_c" in readme
    assert manifest["validation"] == {"validated": False}


def _report(sel, assignment, guarded=None, improvement=True):
    return {
        "format": "bsel-validation/1",
        "building": sel.building,
        "start": "01-01",
        "days": 31,
        "assignment": assignment,
        "verdict": {"improvement": improvement, "summary": "x", "reason": "uses 16.4 % more site energy"},
        "objective": {"name": "site"},
        "guarded": guarded,
    }


def test_export_ships_only_what_validation_allows(setup, tmp_path):
    library, sel = setup
    picked = {z: zs.policy_id for z, zs in sel.zones.items()}
    with pytest.raises(ValueError, match="has not been validated"):
        export_selection(sel, library, tmp_path / "x.zip")
    with pytest.raises(ValueError, match="not better than the building's own controller"):
        export_selection(sel, library, tmp_path / "x.zip", validation=_report(sel, picked, improvement=False))
    everything_back = {"assignment": dict.fromkeys(picked), "verdict": {"improvement": False}, "choice": "default"}
    with pytest.raises(ValueError, match="nothing to export"):
        export_selection(sel, library, tmp_path / "x.zip", validation=_report(sel, picked, everything_back))
    other = {z: "another/0" for z in picked}
    with pytest.raises(ValueError, match="other policies than this selection"):
        export_selection(sel, library, tmp_path / "x.zip", validation=_report(sel, other))
    assert not (tmp_path / "x.zip").exists()
    keep = next(iter(picked))
    guarded = {
        "assignment": {z: (p if z == keep else None) for z, p in picked.items()},
        "verdict": {"improvement": True, "summary": "improvement: saves 3.0 %", "energy_change": -0.03},
        "choice": "kept zones",
        "reverted": {z: "its policy does not help" for z in picked if z != keep},
    }
    out = export_selection(sel, library, tmp_path / "g.zip", validation=_report(sel, picked, guarded))
    with zipfile.ZipFile(out) as zf:
        manifest = json.loads(zf.read("manifest.json"))
    assert list(manifest["zones"]) == [keep]
    val = manifest["validation"]
    assert val["validated"] and val["guarded"] and val["choice"] == "kept zones"
    assert val["default_controller_zones"] == sorted(z for z in picked if z != keep)


def test_export_errors(setup, tmp_path):
    library, sel = setup
    with pytest.raises(ValueError, match="not in the selection"):
        export_selection(sel, library, tmp_path / "x.zip", zones=["Nope"], allow_unvalidated=True)
    data = sel.to_dict()
    data["zones"]["Core_mid"]["policy_id"] = "missing/0"
    with pytest.raises(ValueError, match="'missing/0' is not in the library"):
        export_selection(data, library, tmp_path / "x.zip", allow_unvalidated=True)
    assert not (tmp_path / "x.zip").exists()


def test_selection_belongs_to_its_building_and_library(setup, tmp_path):
    from bsel.buildings import get_building

    library, sel = setup
    denver, sf = get_building("B_Denver"), get_building("B_SF")
    mine = Selection.from_dict({**sel.to_dict(), "building_fingerprint": denver.fingerprint})
    mine.check_building(denver)  # the building it was made for
    with pytest.raises(ValueError, match="made for another weather file than B_SF"):
        mine.check_building(sf)  # same model file, other weather and rotation
    mine.library["digest"] = library.digest
    mine.check_library(library)
    mine.library["digest"] = "0123456789abcdef"
    with pytest.raises(ValueError, match="made from library 0123456789abcdef"):
        export_selection(mine, library, tmp_path / "x.zip", allow_unvalidated=True)


def test_export_ships_a_refined_assignment_with_constants_and_floors(setup, tmp_path):
    """A refined, guarded assignment: one zone runs another library policy than its pick, one holds a constant
    fraction; each zone's floor is applied inside its model, and the zip runs without bsel."""
    library, sel = setup
    picked = {z: zs.policy_id for z, zs in sel.zones.items()}
    first, second = list(picked)[:2]
    other = next(pid for pid in library.ids if pid != picked[first])
    refined = {z: None for z in picked} | {first: other, second: "fixed:0.200"}
    guarded = {
        "assignment": refined,
        "verdict": {"improvement": True, "summary": "improvement: saves 30.0 %", "energy_change": -0.3},
        "choice": "refined",
        "reverted": {},
    }
    report = {**_report(sel, picked, guarded), "floors": {first: 0.45, second: 0.25}}
    out = export_selection(sel, library, tmp_path / "r.zip", validation=report)
    with zipfile.ZipFile(out) as zf:
        manifest = json.loads(zf.read("manifest.json"))
    z = manifest["zones"]
    assert set(z) == {first, second}
    assert z[first]["policy_id"] == other and z[first]["refined"] and z[first]["selected_policy_id"] == picked[first]
    assert z[first]["floor"] == 0.45 and z[first]["score"] is None  # the pick's scores are not the policy's
    assert z[second]["fixed_fraction"] == 0.2 and z[second]["floor"] == 0.25
    states = tmp_path / "states.npy"
    np.save(states, _states())
    result = tmp_path / "actions.npz"
    subprocess.run([sys.executable, "-c", _CHILD, str(out), str(states), str(result)], check=True)
    actions = np.load(result)
    np.testing.assert_allclose(actions[second], 0.25, atol=1e-7)  # the constant 0.2, raised to its floor 0.25
    own = library.policy(library.ids.index(other)).act(_states(), deterministic=True).reshape(-1)
    np.testing.assert_allclose(actions[first], np.maximum(own, 0.45), atol=1e-5)  # the floor inside the model
    assert (actions[first] >= 0.45 - 1e-7).all()
    # the plan the app's Export page shows is what the zip holds, zone by zone
    plan = export_plan(sel, validation=report)
    assert [r["zone"] for r in plan] == list(picked)
    shipped = {r["zone"]: r for r in plan if r["exported"]}
    assert set(shipped) == set(z)
    for zone, row in shipped.items():
        assert (row["policy_id"], row["fixed_fraction"], row["floor"]) == (
            z[zone]["policy_id"],
            z[zone].get("fixed_fraction"),
            z[zone]["floor"],
        )
    assert sorted(r["zone"] for r in plan if not r["exported"]) == manifest["validation"]["default_controller_zones"]
    with pytest.raises(ValueError, match="not better than the building's own controller"):
        export_plan(sel, validation=_report(sel, picked, improvement=False))
