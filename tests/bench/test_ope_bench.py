"""bsel.bench.ope: bank size option, JSON line."""

from __future__ import annotations

import json

import pytest
import torch

from bsel.bench import ope
from bsel.logs import load_logs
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


def test_zones_option_takes_the_first_zones_and_states_the_floor(library_size, capsys):
    before = torch.get_num_threads()
    try:
        out = ope.main(policies=16, zones=3, threads=2, loop_policies=1, n_bootstrap=5)
    finally:
        torch.set_num_threads(before)
    printed = capsys.readouterr().out
    assert json.loads(printed.strip().splitlines()[-1]) == out
    assert out["n_zones"] == 3 and out["logs"] == "B_Denver_jan.csv" and out["threads"] == 2
    assert out["cpu"] and printed.startswith("CPU: ")
    # the floor is the products' FLOPs at the measured single-core rate: the figures in the JSON are consistent
    bank, _, _ = ope._bank(DEFAULT_LIBRARY_DIR, 16)
    # (each JSON figure has 4 significant digits, total_s 3 decimals)
    assert out["gflop"] == pytest.approx(ope.gradient_pass_flops(bank, out["rows"]) / 1e9, rel=1e-3)
    assert out["floor_s"] == pytest.approx(out["gflop"] / out["matmul_gflops_1core"] / 2, rel=2e-3)
    assert out["ratio_to_floor"] == pytest.approx(out["total_s"] / out["floor_s"], rel=2e-3, abs=5e-4 / out["floor_s"])
    assert set(out["stages_s"]) >= {"load_logs", "warm_up", "calibrate_matmul", "score", "loop"}
    assert out["max_rel_diff_vs_loop"] <= 1e-5  # the batched path and the per-policy loop (tests/ope tolerance)
    for bad in (0, -2, True):
        with pytest.raises(ValueError, match="zones"):
            ope.main(policies=4, zones=bad, loop_policies=1, n_bootstrap=0)


def test_flops_of_the_gradient_pass():
    bank, _, _ = ope._bank(DEFAULT_LIBRARY_DIR, 2)
    # per policy and row: actor + critic forward 2 * 2 * (6*64 + 64*64 + 64), backward 2 * (64 + 2*64*64 + 6*64)
    assert ope.gradient_pass_flops(bank, 10) == 2 * 10 * (4 * (384 + 4096 + 64) + 2 * (64 + 8192 + 384))
    assert ope.matmul_gflops(100, repeats=3) > 0


@pytest.mark.slow
def test_large_building_logs_are_generated_once_and_scored(tmp_path, library_size):
    """One simulated day of the 86-zone outpatient building (EnergyPlus), cached, then benched on 20 of its zones."""
    path, gen_s = ope.large_building_logs(tmp_path, days=1)
    assert gen_s > 0 and path.exists() and path.with_suffix(".json").exists()
    assert len(load_logs(path).zones) == 86
    again, gen_again = ope.large_building_logs(tmp_path, days=1)
    assert again == path and gen_again == 0.0
    before = torch.get_num_threads()
    try:
        out = ope.main(logs=path, zones=20, policies=8, threads=1, loop_policies=1, n_bootstrap=5)
    finally:
        torch.set_num_threads(before)
    assert out["n_zones"] == 20 and out["logs"] == path.name and out["max_rel_diff_vs_loop"] <= 1e-5
