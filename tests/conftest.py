"""Suite-wide fixtures."""

from __future__ import annotations

import sys

import pytest


@pytest.fixture(autouse=True)
def _restore_main_module():
    """Streamlit's ``AppTest.from_function`` leaves ``sys.modules['__main__']`` pointing at its temporary script;
    a later ``multiprocessing`` spawn would then re-run that script in the child and die (``__args`` undefined).
    Restore the real ``__main__`` after every test so test order cannot matter."""
    main = sys.modules.get("__main__")
    yield
    if main is not None:
        sys.modules["__main__"] = main
