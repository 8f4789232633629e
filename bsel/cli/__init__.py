"""The ``bsel`` command line (typer): one small module per command group, assembled here.

Each module builds records from its options, calls the library (the jobs of :mod:`bsel.workflows`) and prints
the result; no algorithm lives in the command line. A module holds one ``app = typer.Typer(...)``: without a
``name`` its commands are top-level commands (``bsel validate``), with ``name="logs"`` they form a group
(``bsel logs check``). A module that adds a command to another module's group imports that module's ``app``
and decorates it. To add commands, write ``bsel/cli/<group>.py`` and add the module to :data:`COMMAND_MODULES`
(the order there is the order of ``bsel --help``: top-level commands first, then the groups).
"""

from __future__ import annotations

import typer

from bsel.cli import (
    baseline,
    bench,
    buildings,
    deploy,
    experiments,
    finetune,
    library,
    logs,
    logs_import,
    research,
    selection,
    validation,
)

__all__ = ["COMMAND_MODULES", "app", "main"]

#: The command modules, in the order ``bsel --help`` lists them.
COMMAND_MODULES = (
    buildings,
    selection,
    validation,
    finetune,
    baseline,
    research,
    deploy,
    logs,
    logs_import,
    bench,
    library,
    experiments,
)

app = typer.Typer(help="Policy selection for transfer learning in building control.", no_args_is_help=True)
for _typer in dict.fromkeys(m.app for m in COMMAND_MODULES):  # a module extending another's group shares its app
    app.add_typer(_typer)


def main() -> None:  # pragma: no cover - console entry
    app()
