"""Provenance of shipped artefacts: which command and which code version produced them."""

from __future__ import annotations

import datetime as dt
import functools
import shlex
import subprocess
import sys
from pathlib import Path

from bsel import __version__

REPO_ROOT = Path(__file__).resolve().parents[1]


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """``bsel <version>+<git commit>[-dirty]`` of the running code (the version alone outside a git checkout);
    asked of git once per process, since the code a process runs is the code it loaded."""
    try:
        commit = subprocess.run(
            ["git", "-C", str(REPO_ROOT), "rev-parse", "--short=12", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(REPO_ROOT), "status", "--porcelain", "--untracked-files=no", "--", "bsel"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        return f"bsel {__version__}+{commit}{'-dirty' if dirty else ''}"
    except (OSError, subprocess.SubprocessError):
        return f"bsel {__version__}"


def command_line() -> str:
    """The command that is running, as a user would type it (``bsel ...`` for the console script)."""
    argv = list(sys.argv)
    if argv and Path(argv[0]).name in ("bsel", "__main__.py", "cli.py"):
        argv[0] = "bsel"
    return shlex.join(argv)


def stamp() -> dict[str, str]:
    """A provenance record: command, code version, UTC time."""
    return {
        "command": command_line(),
        "code_version": code_version(),
        "created_utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }


@functools.lru_cache(maxsize=1)
def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; the platform's processor string elsewhere): benchmarks print it
    next to their figures, since speeds differ by up to 2x between machines."""
    import platform

    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace").splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()
