"""The library's sets: the default set of an objective, several sets combined, and the CLI's choice of set."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from bsel.cli import app
from bsel.policies import PolicyLibrary
from bsel.policies.sets import (
    LIBRARY_SETS,
    default_set,
    load_library_folders,
    parse_library_sets,
    sets_of_record,
)
from tests.factories import make_library

REPO_ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    ("objective", "expected"),
    [("site", "site"), ("heating", "heating"), ("heating+cooling", "heating"), ("cost", "site"), ("carbon", "site")],
)
def test_the_default_set_is_the_one_trained_for_the_objective(objective, expected):
    assert default_set(objective) == expected
    assert parse_library_sets("", objective) == (expected,)


def test_set_names_are_parsed_and_checked():
    assert parse_library_sets("heating,site") == ("heating", "site")
    assert parse_library_sets("site, site") == ("site",)
    assert parse_library_sets("all") == tuple(LIBRARY_SETS)
    with pytest.raises(ValueError, match=r"unknown library set\(s\) \['reheat'\]; known: heating, site"):
        parse_library_sets("reheat")
    assert sets_of_record({"name": "policy_library"}) == ("heating",)
    assert sets_of_record({"sets": ["heating", "site"]}) == ("heating", "site")


def test_combined_sets_keep_every_policy_its_weights_and_states(tmp_path):
    first = make_library(tmp_path / "a", n_policies=3)
    second = make_library(tmp_path / "b", n_policies=2, seed=10)
    combined = load_library_folders([("a", tmp_path / "a"), ("b", tmp_path / "b")])
    assert len(combined) == 5 and combined.name == "a+b"
    assert combined.ids == ["a:rand/0", "a:rand/1", "a:rand/2", "b:rand/0", "b:rand/1"]
    assert list(combined.manifest["library_set"]) == ["a"] * 3 + ["b"] * 2
    assert combined.policy_digests == first.policy_digests + second.policy_digests
    assert combined.folders == (("a", str(tmp_path / "a")), ("b", str(tmp_path / "b")))
    np.testing.assert_array_equal(combined.visited_states(4), second.visited_states(1))
    np.testing.assert_array_equal(combined.visited_states(0), first.visited_states(0))
    obs = np.random.default_rng(1).normal(size=(7, 6)).astype(np.float32)
    assert torch.equal(combined.bank.deterministic_action(obs)[3:], second.bank.deterministic_action(obs))
    again = load_library_folders(combined.folders)
    assert again.digest == combined.digest
    single = load_library_folders([("a", tmp_path / "a")])
    assert single.ids == first.ids and single.digest == first.digest and single.sets == ()
    # a loaded library (a cached one, in the app) keeps its own name when a set view is made of it
    view = load_library_folders([("x", tmp_path / "a")], loader=lambda folder: first)
    assert view.name == "x" and first.name == "a" and first.folders == (("a", str(tmp_path / "a")),)
    assert view.bank is first.bank and view.digest == first.digest
    with pytest.raises(ValueError, match="at least one"):
        PolicyLibrary.combine({})


def test_cli_names_a_bad_set_and_refuses_a_folder_and_a_set_together(tmp_path):
    logs = REPO_ROOT / "sample_logs" / "B_Denver_jan.csv"
    runner = CliRunner()
    bad = runner.invoke(app, ["rank", str(logs), "-b", "B_Denver", "--library-set", "reheat"])
    assert bad.exit_code != 0 and "unknown library set(s) ['reheat']" in bad.output
    both = runner.invoke(
        app, ["rank", str(logs), "-b", "B_Denver", "--library-set", "site", "--library", str(tmp_path)]
    )
    assert both.exit_code == 2 and "give --library or --library-set, not both" in both.output


def test_the_shipped_sets_together_select_and_export_with_the_sets_recorded(tmp_path):
    """Both shipped sets searched at once for one zone of the sample logs; export finds them again from the
    selection's record alone."""
    import json
    import zipfile

    sizes = {name: len(PolicyLibrary.load(folder)) for name, folder in LIBRARY_SETS.items()}
    runner = CliRunner()
    selection = tmp_path / "sel.json"
    logs = REPO_ROOT / "sample_logs" / "B_Denver_jan.csv"
    args = ["select", str(logs), "-b", "B_Denver", "--library-set", "all", "--zone", "Core_mid", "--clusters", "3"]
    picked = runner.invoke(app, [*args, "--out", str(selection)])
    assert picked.exit_code == 0, picked.output
    record = json.loads(selection.read_text())
    assert record["library"]["sets"] == list(LIBRARY_SETS) and record["library"]["name"] == "+".join(LIBRARY_SETS)
    assert record["library"]["n_policies"] == sum(sizes.values())
    pick = record["zones"]["Core_mid"]["policy_id"]
    assert pick.split(":", 1)[0] in LIBRARY_SETS
    out = tmp_path / "policies.zip"
    exported = runner.invoke(app, ["export", str(selection), "--unvalidated", "--out", str(out)])
    assert exported.exit_code == 0, exported.output
    with zipfile.ZipFile(out) as zf:
        assert json.loads(zf.read("manifest.json"))["zones"]["Core_mid"]["policy_id"] == pick
    # another set than the one recorded holds other weights: refused with the reason
    wrong = runner.invoke(app, ["export", str(selection), "--unvalidated", "--library-set", "site", "--out", str(out)])
    assert wrong.exit_code != 0 and "this selection was made from library" in wrong.output


def test_the_app_uses_the_objective_set_the_chosen_sets_or_its_folder(tmp_path, monkeypatch):
    from types import SimpleNamespace

    from bsel.app.settings import AppSettings
    from bsel.app.state import SelectionOptions, library_folders, selection_library_folders

    monkeypatch.delenv("BSEL_LIBRARY_DIR", raising=False)
    shipped = AppSettings.from_env()
    assert shipped.library_dir is None
    site, heating = str(LIBRARY_SETS["site"]), str(LIBRARY_SETS["heating"])
    assert library_folders(shipped, SelectionOptions()) == (("site", site),)
    assert library_folders(shipped, SelectionOptions(reward="heating")) == (("heating", heating),)
    both = SelectionOptions(reward="heating", library_set="all")
    assert library_folders(shipped, both) == (("heating", heating), ("site", site))
    made = SimpleNamespace(library={"sets": ["site"]})  # the part of a Selection the function reads
    assert selection_library_folders(made, shipped) == [["site", site]]
    older = SimpleNamespace(library={"name": "policy_library"})
    assert selection_library_folders(older, shipped) == [["heating", heating]]
    monkeypatch.setenv("BSEL_LIBRARY_DIR", str(tmp_path / "lib"))
    own = AppSettings.from_env()
    assert library_folders(own, both) == (("lib", str(tmp_path / "lib")),)
    assert selection_library_folders(made, own) == [["lib", str(tmp_path / "lib")]]
