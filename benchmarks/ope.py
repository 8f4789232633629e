"""Moved to :mod:`bsel.bench.ope` (part of the installed package); kept for old imports."""

from bsel.bench.ope import *  # noqa: F403
from bsel.bench.ope import cli, main  # noqa: F401

if __name__ == "__main__":
    cli()
