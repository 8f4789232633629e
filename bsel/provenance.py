"""Provenance of shipped artefacts: which command and which code version produced them."""

from __future__ import annotations

import datetime as dt
import functools
import os
import shlex
import subprocess
import sys
from pathlib import Path

from bsel import __version__

REPO_ROOT = Path(__file__).resolve().parents[1]


def _git(*args: str) -> str:
    """``git -C <repo> args`` (read-only: no optional locks) -> its stdout; ``OSError`` /
    ``SubprocessError`` when git or the checkout is missing."""
    return subprocess.run(
        ["git", "-C", str(REPO_ROOT), *args],
        capture_output=True,
        text=True,
        timeout=5,
        check=True,
        env={**os.environ, "GIT_OPTIONAL_LOCKS": "0"},
    ).stdout.strip()


@functools.lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The full commit of the checkout the running code comes from (``None`` outside a git checkout); asked of
    git once per process, since the code a process runs is the code it loaded."""
    try:
        return _git("rev-parse", "HEAD") or None
    except (OSError, subprocess.SubprocessError):
        return None


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """``bsel <version>+<git commit>[-dirty]`` of the running code (the version alone outside a git checkout):
    the one code version every record carries (selections, exports, stored runs, libraries, documents)."""
    commit = git_commit()
    if commit is None:
        return f"bsel {__version__}"
    try:
        dirty = _git("status", "--porcelain", "--untracked-files=no", "--", "bsel")
    except (OSError, subprocess.SubprocessError):
        dirty = ""
    return f"bsel {__version__}+{commit[:12]}{'-dirty' if dirty else ''}"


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
