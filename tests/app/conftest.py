"""Shared fixture of the app tests that start the whole app: a tiny seeded library and a temporary store."""

from __future__ import annotations

import pytest

from tests.app import TINY_LIBRARY
from tests.factories import make_library


@pytest.fixture(scope="module")
def app_env(tmp_path_factory):
    """The app's environment: ``BSEL_LIBRARY_DIR`` (30 random policies in the real format), ``BSEL_STORE`` and
    ``BSEL_APP_TMP`` in a temporary folder, for one test module."""
    root = tmp_path_factory.mktemp("app-env")
    library = make_library(root / "library", **TINY_LIBRARY).directory
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("BSEL_LIBRARY_DIR", str(library))
        mp.setenv("BSEL_STORE", str(root / "results" / "bsel.duckdb"))
        mp.setenv("BSEL_APP_TMP", str(root / "tmp"))
        mp.delenv("BSEL_MAX_CSV_MB", raising=False)
        yield root
