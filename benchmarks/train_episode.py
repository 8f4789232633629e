"""Moved to :mod:`bsel.bench.train_episode` (part of the installed package); kept for old imports."""

from bsel.bench.train_episode import *  # noqa: F403
from bsel.bench.train_episode import main

if __name__ == "__main__":
    main()
