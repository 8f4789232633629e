"""The workflows' option records: what they accept, what they refuse, and what they derive."""

from __future__ import annotations

import pytest

from bsel.objective import DEFAULT_OBJECTIVE
from bsel.workflows.finetune import FinetuneOptions, training_assignment
from bsel.workflows.validate import ValidateOptions


def test_validate_options_count_the_phases_a_job_reports():
    assert ValidateOptions().objective.name == DEFAULT_OBJECTIVE == "site"
    assert ValidateOptions().phases() == 5  # default, selected, refinement, guard, the shipped run
    assert ValidateOptions(guard=False, refine=False, baseline=True).phases() == 3
    # rotation: the default and one run per calendar month (January 15 + 31 days: January and February)
    assert ValidateOptions(start="01-15", days=31, rotate=True).phases() == 3


def test_finetune_options_one_config_per_method_and_seed():
    options = FinetuneOptions(methods=("transfer", "marl", "transfer"), seeds=(0, 3), days=2, episodes=1)
    assert [(c.method, c.seed) for c in options.configs()] == [
        ("transfer", 0),
        ("transfer", 3),
        ("marl", 0),
        ("marl", 3),
    ]
    assert {c.objective for c in options.configs()} == {DEFAULT_OBJECTIVE}
    with pytest.raises(ValueError, match=r"--method: unknown method\(s\) ppo; expected one of transfer"):
        FinetuneOptions(methods=("ppo",))
    with pytest.raises(ValueError, match="episodes must be >= 1"):
        FinetuneOptions(episodes=0).configs()


def test_a_zone_holding_a_constant_trains_nothing():
    assert training_assignment({"a": "run/1", "b": "fixed:0.300", "c": None}) == {"a": "run/1", "b": None, "c": None}
