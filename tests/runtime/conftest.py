"""Fixtures of the runtime tests: a selection of the small test library, exported with bsel's own functions."""

from __future__ import annotations

import pytest

from bsel.selection import SelectionConfig, export_selection, select
from tests.factories import GROUPED, make_library
from tests.selection.test_two_step import KNOWN, KnownScorer, build_logs

#: The building of the rehearsal tests (the same model as B_Denver, whose logs the test selection is made from).
BUILDING = "B_SF"


@pytest.fixture(scope="session")
def library(tmp_path_factory):
    return make_library(tmp_path_factory.mktemp("runtime-lib"), **GROUPED)


@pytest.fixture(scope="session")
def selection(library):
    config = SelectionConfig(n_representatives=2, seed=2)
    stamp = dict(building=BUILDING, created_utc="2026-01-01T00:00:00Z", code_version="bsel test")
    return select(library, build_logs(), config, scorer=KnownScorer(KNOWN), **stamp)


@pytest.fixture(scope="session")
def package_zip(library, selection, tmp_path_factory):
    """The selection exported without a validation report: no floor in the manifest, so the runtime takes each
    zone's floor from the building's own minimum point."""
    out = tmp_path_factory.mktemp("runtime-pkg") / "package.zip"
    return export_selection(selection, library, out, created_utc="2026-01-02T00:00:00Z", allow_unvalidated=True)


@pytest.fixture(scope="session")
def floored_zip(library, selection, tmp_path_factory):
    """The selection exported with a (guarded) validation report that gives each zone a ventilation floor."""
    picked = {z: zs.policy_id for z, zs in selection.zones.items()}
    report = {
        "format": "bsel-validation/1",
        "building": selection.building,
        "start": "01-03",
        "days": 1,
        "assignment": picked,
        "verdict": {"improvement": True, "summary": "improvement", "energy_change": -0.01},
        "guarded": {
            "assignment": picked,
            "verdict": {"improvement": True, "summary": "improvement", "energy_change": -0.01},
            "choice": "selected",
            "reverted": {},
        },
        "floors": {"Core_mid": 0.6, "Perimeter_bot_ZN_1": 0.2},
    }
    out = tmp_path_factory.mktemp("runtime-pkg") / "floored.zip"
    return export_selection(selection, library, out, created_utc="2026-01-02T00:00:00Z", validation=report)
