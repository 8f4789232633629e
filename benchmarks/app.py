"""Moved to :mod:`bsel.bench.app` (part of the installed package); kept for old imports."""

from bsel.bench.app import *  # noqa: F403
from bsel.bench.app import main

if __name__ == "__main__":
    main()
