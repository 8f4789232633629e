"""Fixtures of the validation tests: those of the experiment tests (a tiny random library, Ray)."""

from tests.experiments.conftest import *  # noqa: F403
