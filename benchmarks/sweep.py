"""Moved to :mod:`bsel.bench.sweep` (part of the installed package); kept for old imports."""

from bsel.bench.sweep import *  # noqa: F403
from bsel.bench.sweep import main

if __name__ == "__main__":
    main()
