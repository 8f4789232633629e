"""The session's inputs, loaded through the caches, with what went wrong kept instead of raised.

Every page starts with :func:`load_inputs`; :func:`require` then shows what is missing (with a link to the page
that fixes it) and tells the page whether it can go on.
"""

from __future__ import annotations

from dataclasses import dataclass

import streamlit as st

from bsel.app.loaders import cached_logs, cached_model, load_library
from bsel.app.settings import AppSettings
from bsel.app.state import (
    BuildingChoice,
    LogsChoice,
    get_building_choice,
    get_logs_choice,
    get_settings,
    library_folders,
)
from bsel.app.ui import error_message
from bsel.logs import LogTable
from bsel.policies import PolicyLibrary
from bsel.sim.model import BuildingModel

__all__ = ["Inputs", "load_inputs", "require"]

_FIX_PAGE = {"model": "pages/building.py", "logs": "pages/logs.py", "library": None}
_WHAT = {"model": "Building", "logs": "Logs", "library": "Policy library"}


@dataclass
class Inputs:
    """Loaded inputs of the session; ``errors[name]`` holds why one could not be loaded."""

    settings: AppSettings
    building: BuildingChoice
    logs_choice: LogsChoice
    model: BuildingModel | None = None
    logs: LogTable | None = None
    library: PolicyLibrary | None = None
    #: ``(name, folder)`` pairs of the library (:func:`bsel.app.state.library_folders`)
    library_folders: tuple[tuple[str, str], ...] = ()
    errors: dict[str, BaseException] | None = None

    @property
    def zones(self) -> tuple[str, ...] | None:
        return None if self.model is None else tuple(self.model.zone_names)

    @property
    def library_key(self) -> tuple:
        """Hashable identity of the loaded library (its folder and manifest version)."""
        from bsel.app.loaders import folders_fingerprint

        return (self.library_folders, folders_fingerprint(self.library_folders))


def load_inputs(*what: str) -> Inputs:
    """Load ``"model"``, ``"logs"`` and/or ``"library"`` (all three by default); logs need the model."""
    what = what or ("model", "logs", "library")
    settings = get_settings()
    inputs = Inputs(
        settings, get_building_choice(), get_logs_choice(), errors={}, library_folders=library_folders(settings)
    )
    if "model" in what or "logs" in what:
        try:
            inputs.model = cached_model(str(inputs.building.spec().model_path))
        except Exception as exc:  # noqa: BLE001 - shown by require()
            inputs.errors["model"] = exc
    if "logs" in what:
        if not inputs.logs_choice.sources:
            inputs.errors["logs"] = LookupError("no logs loaded yet: upload the BMS log CSVs on the Logs page")
        elif inputs.model is not None:
            try:
                inputs.logs = cached_logs(inputs.logs_choice.key, inputs.zones)
            except Exception as exc:  # noqa: BLE001
                inputs.errors["logs"] = exc
    if "library" in what:
        try:
            inputs.library = load_library(inputs.library_folders)
        except Exception as exc:  # noqa: BLE001
            inputs.errors["library"] = exc
    return inputs


def _no_library_yet(inputs: Inputs) -> bool:
    from bsel.app.loaders import folders_fingerprint

    return folders_fingerprint(inputs.library_folders) is None


def require(inputs: Inputs, *what: str) -> bool:
    """Show an error for each required input that is missing; True when all are there."""
    ok = True
    for name in what:
        if getattr(inputs, name) is not None:
            continue
        ok = False
        exc = (inputs.errors or {}).get(name)
        message = error_message(exc) if exc is not None else "not loaded"
        if isinstance(exc, LookupError) or (name == "library" and _no_library_yet(inputs)):
            st.info(message)  # nothing is wrong: an input is simply not there yet
        else:
            st.error(f"{_WHAT[name]}: {message}")
        page = _FIX_PAGE.get(name)
        if page:
            st.page_link(page, label=f"Go to the {_WHAT[name]} page", icon=":material/arrow_forward:")
    return ok
