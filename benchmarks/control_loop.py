"""Moved to :mod:`bsel.bench.control_loop` (part of the installed package); kept for old imports."""

from bsel.bench.control_loop import *  # noqa: F403
from bsel.bench.control_loop import main

if __name__ == "__main__":
    main()
