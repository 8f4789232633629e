"""What every command module of :mod:`bsel.cli` shares: the ``error:`` line and exit codes, the option help
texts, and the loaders of buildings, libraries, logs, selection options and objectives (each reports bad input
the same way in every command)."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import typer

from bsel.buildings import BUILDING_KEYS, get_building
from bsel.errors import BselError, exit_code
from bsel.objective import DEFAULT_OBJECTIVE

__all__ = [
    "BUILDING_HELP",
    "COMFORT_HELP",
    "FOLDER_HELP",
    "LIBRARY_HELP",
    "LIBRARY_SET_HELP",
    "OBJECTIVE_HELP",
    "RAY_HELP",
    "STUDY_SET_HELP",
    "WEATHER_HELP",
    "WEIGHTS_HELP",
    "command",
    "fail",
    "fail_exc",
    "load_library",
    "load_logs",
    "num",
    "objective_of",
    "parse_floats",
    "pct",
    "resolve_building",
    "selection_config",
    "selection_library_record",
]

BUILDING_HELP = f"bundled building ({', '.join(BUILDING_KEYS)}) or a model path (.idf/.epJSON) with --weather"
WEATHER_HELP = "EPW weather file (needed with a model path; overrides a bundled building's weather)"
OBJECTIVE_HELP = (
    "what to minimise: site (every HVAC carrier 1 kWh/kWh, plus comfort; the default), source, cost, carbon "
    "(see --weights), or the thesis rewards heating (reheat only) and heating+cooling"
)
WEIGHTS_HELP = "carrier weights, e.g. electricity=0.3,natural_gas=0.08 (per kWh; cost and carbon need every carrier)"
COMFORT_HELP = "kWh-equivalent per K*h of zone discomfort (default 20 for the whole-building objectives)"
RAY_HELP = "address of an existing Ray cluster to run the simulations on (also RAY_ADDRESS; default: local processes)"


FOLDER_HELP = "library folder (default: the thesis set, policy_library; the site set is policy_library/site)"
LIBRARY_HELP = "library folder (default: the set(s) of --library-set)"
STUDY_SET_HELP = "library set(s), comma-separated: heating (the thesis set; the default), site, or all"
LIBRARY_SET_HELP = (
    "library set(s), comma-separated: heating (the thesis set), site, or all (default: the set of the "
    "objective; for a selection file, the sets it was made from)"
)


def fail(message: str, code: int = 1) -> None:
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code)


def parse_floats(text: str, option: str) -> tuple[float, ...]:
    """A comma-separated list of numbers given to ``option``; a clear error names the item that is not one."""
    values = []
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        try:
            values.append(float(item))
        except ValueError:
            fail(f"{option}: {item!r} is not a number (expected comma-separated numbers such as 0.1,0.3)", 2)
    return tuple(values)


def fail_exc(exc: BaseException) -> None:
    """``fail`` with an exception's message and its class's exit code (2, bad input, for plain ``ValueError``,
    ``KeyError`` and missing files)."""
    message = exc.args[0] if isinstance(exc, KeyError) and not isinstance(exc, BselError) and exc.args else str(exc)
    fail(str(message), exit_code(exc) if isinstance(exc, BselError) else 2)


def command(typer_app: typer.Typer, *args, **kwargs):
    """``typer_app.command(...)`` whose function reports every :class:`bsel.errors.BselError` as one ``error:``
    line and the exit code of its class (:func:`bsel.errors.exit_code`), never as a traceback."""

    def register(fn):
        @functools.wraps(fn)
        def run(*a, **k):
            try:
                return fn(*a, **k)
            except BselError as exc:
                fail(str(exc), exit_code(exc))

        return typer_app.command(*args, **kwargs)(run)

    return register


def resolve_building(building: str, weather: Path | None):
    """The building spec, with its model loaded once (a file that is not a usable EnergyPlus model is reported
    here, the same way by every command)."""
    try:
        spec = get_building(building, weather)
        spec.load()
    except (KeyError, FileNotFoundError, ValueError) as exc:
        fail_exc(exc)
    return spec


def load_library(
    library_dir: Path | None, library_set: str = "", objective: str = DEFAULT_OBJECTIVE, selection: Path | None = None
):
    """The library of ``--library DIR`` or of ``--library-set`` (default: the set trained for ``objective``, or
    the sets the ``selection`` file records)."""
    from bsel.policies import PolicyLibrary
    from bsel.policies.library import LibraryError
    from bsel.policies.sets import load_library_sets, parse_library_sets, sets_of_record

    if library_dir is not None and library_set:
        fail("give --library or --library-set, not both", 2)
    try:
        if library_dir is not None:
            return PolicyLibrary.load(library_dir)
        if not library_set and selection is not None:
            names = sets_of_record(selection_library_record(selection))
        else:
            names = parse_library_sets(library_set, objective)
        return load_library_sets(names)
    except (LibraryError, ValueError) as exc:
        fail_exc(exc)


def selection_library_record(path: Path) -> dict:
    """The ``library`` record of a selection file ({} when the file cannot be read: its command reports that)."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8")).get("library") or {}
    except (OSError, ValueError, AttributeError):
        return {}


def load_logs(files: list[Path], spec):
    """The log table of ``files`` (concatenated) checked against the building's zones; a sidecar that names
    another building is a warning on stderr."""
    from bsel.logs import LogTable, LogValidationError, load_logs
    from bsel.logs.generate import sidecar_mismatch

    zones = spec.load().zone_names
    try:
        tables = [load_logs(f, zones=zones) for f in files]
    except (LogValidationError, FileNotFoundError) as exc:
        fail_exc(exc)
    for f in files:
        problem = sidecar_mismatch(f, spec)
        if problem:
            typer.secho(f"warning: {problem}", fg=typer.colors.YELLOW, err=True)
    return tables[0] if len(tables) == 1 else LogTable.concat(tables)


def selection_config(**kw):
    """A :class:`~bsel.selection.SelectionConfig` of the options given (``None``: its default)."""
    from bsel.selection import SelectionConfig

    try:
        return SelectionConfig(**{k: v for k, v in kw.items() if v is not None})
    except (TypeError, ValueError) as exc:
        fail_exc(exc)


def objective_of(name: str, weights: str | None = None, comfort: float | None = None):
    """The :class:`~bsel.objective.Objective` of ``--objective``, ``--weights`` (``carrier=value,...``) and
    ``--comfort-weight``."""
    from bsel.objective import get_objective

    parsed = {}
    for item in (weights or "").split(","):
        if not item.strip():
            continue
        key, _, value = item.partition("=")
        if not _:
            fail(f"--weights: expected carrier=value pairs separated by commas, got {item!r}")
        parsed[key.strip()] = value.strip()
    try:
        return get_objective(name, weights=parsed or None, comfort_weight=comfort)
    except ValueError as exc:
        fail_exc(exc)


def num(x) -> str:
    """A value with two decimals, ``-`` for a missing one (``None`` or NaN)."""
    return "-" if x is None or x != x else f"{x:.2f}"


def pct(x) -> str:
    """A relative change as ``+12.3%``, ``-`` for a missing one."""
    return "-" if x is None or x != x else f"{100 * x:+.1f}%"
