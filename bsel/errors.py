"""The one error family of bsel: what the command line maps to exit codes and the app to messages.

Every error a user can cause or meet (bad input, a model bsel cannot use, a failed simulation, the results store,
the policy library) is a :class:`BselError`; its message names the file, column, row or field and what was
expected. Subclasses keep the built-in base a caller may already catch (``ValueError`` for bad input).
"""

from __future__ import annotations

__all__ = [
    "EXIT_CODES",
    "BselError",
    "InputError",
    "LibraryFormatError",
    "SimulationFailure",
    "StoreFailure",
    "TransportFailure",
    "exit_code",
]


class BselError(Exception):
    """Base of every error bsel reports to a user."""


class InputError(BselError, ValueError):
    """Bad input: a log file, a model, a selection, an objective or an option (exit code 2)."""


class SimulationFailure(BselError, RuntimeError):
    """EnergyPlus failed or a handle was invalid (exit code 3)."""


class StoreFailure(BselError, RuntimeError):
    """The results store could not be read or written (exit code 4)."""


class TransportFailure(BselError, RuntimeError):
    """The deployment runtime could not reach the building's points (a folder, a BACnet device) (exit code 6)."""


class LibraryFormatError(BselError):
    """The policy library is missing or damaged (exit code 5)."""


#: Exit code per error class (the most specific class that matches wins; any other BselError: 1).
EXIT_CODES: dict[type[BselError], int] = {
    InputError: 2,
    SimulationFailure: 3,
    StoreFailure: 4,
    LibraryFormatError: 5,
    TransportFailure: 6,
}


def exit_code(exc: BaseException) -> int:
    """The command line's exit code for ``exc`` (1 for a BselError of no listed class)."""
    for cls in type(exc).__mro__:
        if cls in EXIT_CODES:
            return EXIT_CODES[cls]
    return 1
