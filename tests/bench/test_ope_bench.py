"""bsel.bench.ope: bank size option, JSON line."""

from __future__ import annotations

import json

import pytest
import torch

from bsel.bench import ope
from bsel.policies.library import DEFAULT_LIBRARY_DIR, LibraryError, PolicyLibrary


@pytest.fixture(scope="module")
def library_size():
    try:
        return len(PolicyLibrary.load(DEFAULT_LIBRARY_DIR))
    except LibraryError as exc:  # the library is shipped: its absence is a failure, not a reason to skip
        pytest.fail(f"the shipped policy library does not load: {exc}")


def test_bank_is_padded_or_cut_to_the_policy_count(library_size):
    bank, n_lib, notes = ope._bank(DEFAULT_LIBRARY_DIR, 2 * library_size + 3)
    assert n_lib == library_size and len(bank) == 2 * library_size + 3
    assert bank.ids[:library_size] == bank.ids[library_size : 2 * library_size] and "padded" in notes[-1]
    small, _, notes = ope._bank(DEFAULT_LIBRARY_DIR, 5)
    assert len(small) == 5 and small.ids == bank.ids[:5] and "first 5" in notes[-1]
    same, _, _ = ope._bank(DEFAULT_LIBRARY_DIR, 0)
    assert len(same) == library_size


def test_cli_prints_the_json_line_last(library_size, capsys):
    before = torch.get_num_threads()
    try:
        out = ope.cli(["--policies", "40", "--threads", "1", "--loop-policies", "1", "--bootstrap", "5"])
    finally:
        torch.set_num_threads(before)
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last == out
    assert last["n_policies"] == 40 and last["n_zones"] == 15 and last["threads"] == 1 and last["methods"] == 5
    assert last["loop_extrapolated_from"] == 1 and last["total_s"] > 0 and last["speedup"] > 0
    assert last["max_rel_diff_vs_loop"] <= 1e-9
