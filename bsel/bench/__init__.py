"""Benchmarks behind ``bsel bench ...``: each ``main`` prints its figures and, last, one JSON line.

They are part of the installed package (``python -m bsel.bench.ope --help``); the files they read (``sample_logs/``,
``policy_library/``, the app's ``app.py``) are those of the checkout, found by :func:`checkout_root`.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["checkout_root"]


def checkout_root() -> Path:
    """The source checkout this package lives in (editable install), else the current directory."""
    root = Path(__file__).resolve().parents[2]
    return root if (root / "sample_logs").is_dir() else Path.cwd()
