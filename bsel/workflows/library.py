"""The library's report as one job (``bsel library report``): ``REPORT.md`` with plots, the ``w = 0`` runs held
against the simple references of the source building when the folder has them (``baseline.json``, the last
line of ``bsel baseline --json``), and why each training setting has its value
(:data:`bsel.policies.report.SETTINGS_FILE`)."""

from __future__ import annotations

import json
from pathlib import Path

from bsel.policies.report import BASELINE_FILE, setting_reasons, write_report
from bsel.validation.baseline import BaselineReport

__all__ = ["library_report", "read_baseline"]


def read_baseline(path: str | Path) -> BaselineReport:
    """The ``bsel-baseline/1`` report of the JSON file ``path``; ``ValueError`` naming the file when it is not
    one."""
    path = Path(path)
    try:
        return BaselineReport.from_dict(json.loads(path.read_text(encoding="utf-8")))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def library_report(library_dir: str | Path, n_states: int = 200) -> Path:
    """Write ``REPORT.md`` and its plots into ``library_dir`` (:func:`bsel.policies.report.write_report`);
    returns its path."""
    library_dir = Path(library_dir)
    baseline_path = library_dir / BASELINE_FILE
    baseline = read_baseline(baseline_path) if baseline_path.exists() else None
    return write_report(library_dir, n_states, baseline=baseline, reasons=setting_reasons())
