"""What one browser session has chosen (building, logs, selection options), with the defaults a new session
starts from: the bundled B_Denver building, its sample log and the shipped library, so that the first page a
user sees already shows a result.

The choices are small frozen records kept in ``st.session_state`` under the ``K_*`` keys; pages read them with
the accessors below and replace them whole.
"""

from __future__ import annotations

import contextlib
import re
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import streamlit as st

from bsel.app.settings import SAMPLE_LOGS, AppSettings
from bsel.app.uploads import LogSource, file_digest, new_session_dir
from bsel.buildings import DEFAULT_BUILDING, BuildingSpec, get_building
from bsel.objective import DEFAULT_OBJECTIVE, OBJECTIVE_LABELS

__all__ = [
    "K_BUILDING",
    "K_JOB",
    "K_LOGS",
    "K_OPTIONS",
    "library_folders",
    "selection_library_folders",
    "K_PAGE_ERROR",
    "K_SESSION_DIR",
    "K_SETTINGS",
    "OBJECTIVE_NAMES",
    "REWARD_LABELS",
    "BuildingChoice",
    "LogsChoice",
    "SelectionOptions",
    "get_building_choice",
    "get_logs_choice",
    "get_options",
    "get_settings",
    "init_session",
    "sample_logs_for",
    "session_dir",
    "set_building_choice",
    "set_logs_choice",
    "set_options",
]

K_SETTINGS = "bsel_settings"
K_BUILDING = "bsel_building"
K_LOGS = "bsel_logs"
K_OPTIONS = "bsel_options"
K_SESSION_DIR = "bsel_session_dir"
K_JOB = "bsel_validation_job"
#: The report of the latest finished validation of this session (Export ships its guarded assignment).
K_LAST_VALIDATION = "bsel_last_validation"
#: The unexpected exception of the page's last run (set by :func:`bsel.app.frame.page_guard`).
K_PAGE_ERROR = "bsel_page_error"

#: Reward names as stored (``bsel.store`` ground truth) -> label.
#: The objectives the app offers (cost and carbon need the user's prices or factors: command line only).
#: Every objective's label as the app shows it (without the thesis's reward numbers).
OBJECTIVE_NAMES = {k: re.sub(r"\s*\(thesis reward [\d.]+\)", "", v) for k, v in OBJECTIVE_LABELS.items()}
REWARD_LABELS = {k: OBJECTIVE_NAMES[k] for k in ("site", "source", "heating", "heating+cooling")}
_SESSION_MAX_AGE_S = 24 * 3600


@dataclass(frozen=True)
class BuildingChoice:
    """The building of the session: a registry key, or an uploaded model and weather file."""

    key: str = DEFAULT_BUILDING
    model_path: str | None = None
    weather_path: str | None = None
    north_axis_deg: float = 0.0

    @property
    def custom(self) -> bool:
        return self.model_path is not None

    @property
    def ident(self) -> str:
        """The name used in caches and in the results store."""
        return f"custom:{Path(self.model_path).name}" if self.model_path else self.key

    @property
    def label(self) -> str:
        """The name shown to the user (an upload without the digest prefix of its stored file)."""
        if not self.model_path:
            return self.key
        name = Path(self.model_path).name
        return "custom: " + (name.split("_", 1)[1] if "_" in name else name)

    def spec(self) -> BuildingSpec:
        if self.model_path:
            return get_building(self.model_path, self.weather_path, self.north_axis_deg)
        return get_building(self.key)

    def task_params(self) -> dict[str, Any]:
        """JSON parameters naming the building for a worker task."""
        if self.model_path:
            return {
                "building": self.ident,
                "model_path": self.model_path,
                "weather_path": self.weather_path,
                "north_axis_deg": self.north_axis_deg,
            }
        return {"building": self.key}


@dataclass(frozen=True)
class LogsChoice:
    """The logs of the session: the files (already validated) and whether they are a bundled sample."""

    sources: tuple[LogSource, ...] = ()
    origin: str = "sample"  # "sample" | "upload"

    @property
    def key(self) -> tuple[tuple[str, str, str], ...]:
        """Hashable identity for caches: ``(name, path, digest)`` per file."""
        return tuple((s.name, s.path, s.digest) for s in self.sources)

    @property
    def label(self) -> str:
        if not self.sources:
            return "no logs"
        names = ", ".join(s.name for s in self.sources)
        return f"sample {names}" if self.origin == "sample" else names


@dataclass(frozen=True)
class SelectionOptions:
    """The options of the Selection page; defaults: GK ranks the clusters, the step-5 method is chosen per zone from
    its logs (SNIP*, the thesis's step-5 method, or SNIPW on logs that explore), judged by the site objective."""

    step3_method: str = "gk"
    step5_method: str = "auto"
    reward: str = DEFAULT_OBJECTIVE
    rotate: bool = False
    top_k: int = 5
    seed: int = 0
    k_clusters: int = 0  # 0: elbow of the inertia curve
    n_representatives: int = 5
    n_states: int = 10
    library_set: str = ""  # "": the set trained for the objective; else names of bsel.policies.sets, or "all"
    anchor: float = 0.0  # 0: the two OPE steps; else pick the policies acting most like this fixed fraction


def _sample_digest(path: Path) -> str:
    stat = path.stat()
    cache = st.session_state.setdefault("bsel_digests", {})
    key = (str(path), stat.st_mtime_ns, stat.st_size)
    if key not in cache:
        cache[key] = file_digest(path.read_bytes())
    return cache[key]


def sample_logs_for(building_key: str) -> LogsChoice:
    """The bundled sample log of a bundled building (none for ``A`` or a custom model)."""
    path = SAMPLE_LOGS.get(building_key)
    if path is None or not path.exists():
        return LogsChoice((), "sample")
    return LogsChoice((LogSource(path.name, str(path), _sample_digest(path)),), "sample")


def _prune_old_sessions(root: Path) -> None:
    """Remove upload folders of sessions older than a day (Streamlit has no end-of-session hook)."""
    now = time.time()
    with contextlib.suppress(OSError):
        for folder in root.glob("bsel-app-*"):
            with contextlib.suppress(OSError):
                if folder.is_dir() and now - folder.stat().st_mtime > _SESSION_MAX_AGE_S:
                    shutil.rmtree(folder, ignore_errors=True)


def init_session(settings: AppSettings) -> None:
    """Put the defaults into a new session (idempotent: an existing choice is kept)."""
    ss = st.session_state
    ss[K_SETTINGS] = settings
    if K_SESSION_DIR not in ss or not Path(ss[K_SESSION_DIR]).is_dir():
        settings.tmp_root.mkdir(parents=True, exist_ok=True)
        _prune_old_sessions(settings.tmp_root)
        ss[K_SESSION_DIR] = str(new_session_dir(settings.tmp_root))
    if K_BUILDING not in ss:
        ss[K_BUILDING] = BuildingChoice()
    if K_LOGS not in ss:
        ss[K_LOGS] = sample_logs_for(ss[K_BUILDING].key)
    if K_OPTIONS not in ss:
        ss[K_OPTIONS] = SelectionOptions()


def get_settings() -> AppSettings:
    return st.session_state.get(K_SETTINGS) or AppSettings.from_env()


def session_dir() -> Path:
    return Path(st.session_state[K_SESSION_DIR])


def get_building_choice() -> BuildingChoice:
    return st.session_state.get(K_BUILDING) or BuildingChoice()


def set_building_choice(choice: BuildingChoice) -> None:
    """Change the building; sample logs follow a bundled building, uploaded logs are kept only if they still
    fit (the Logs page re-validates them)."""
    ss = st.session_state
    previous = ss.get(K_BUILDING)
    ss[K_BUILDING] = choice
    logs = ss.get(K_LOGS)
    if previous != choice and (logs is None or logs.origin == "sample"):
        ss[K_LOGS] = sample_logs_for(choice.key) if not choice.custom else LogsChoice((), "sample")


def get_logs_choice() -> LogsChoice:
    return st.session_state.get(K_LOGS) or LogsChoice()


def set_logs_choice(choice: LogsChoice) -> None:
    st.session_state[K_LOGS] = choice


def get_options() -> SelectionOptions:
    return st.session_state.get(K_OPTIONS) or SelectionOptions()


def library_folders(settings: AppSettings | None = None, options: SelectionOptions | None = None):
    """``(name, folder)`` pairs of the library the session uses: ``BSEL_LIBRARY_DIR`` when set, else the sets
    chosen on the Selection page (by default the set trained for the chosen objective)."""
    from bsel.policies.sets import parse_library_sets, set_folders

    settings = settings or get_settings()
    options = options or get_options()
    if settings.library_dir is not None:
        return ((settings.library_dir.name, str(settings.library_dir)),)
    return set_folders(parse_library_sets(options.library_set, options.reward))


def selection_library_folders(selection, settings: AppSettings | None = None) -> list[list[str]]:
    """``[name, folder]`` pairs of the library a selection was made from (the sets its record names, or
    ``BSEL_LIBRARY_DIR``): what the validation and fine-tuning tasks load."""
    from bsel.policies.sets import set_folders, sets_of_record

    settings = settings or get_settings()
    if settings.library_dir is not None:
        return [[settings.library_dir.name, str(settings.library_dir)]]
    return [list(pair) for pair in set_folders(sets_of_record(selection.library))]


def set_options(options: SelectionOptions) -> None:
    st.session_state[K_OPTIONS] = options
