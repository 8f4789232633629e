"""A small Markdown table writer (no extra dependency), for generated reports."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd


def markdown_table(
    frame: pd.DataFrame, floatfmt: str = ".2f", *, missing: str = "-", booleans: tuple[str, str] | None = None
) -> str:
    """``frame`` as a GitHub Markdown table.

    Floats (Python or NumPy) are formatted with ``floatfmt``; a NaN or infinite float and ``None`` are shown as
    ``missing``; booleans as ``booleans = (true_word, false_word)`` when given, else as ``True`` / ``False``; a
    ``|`` inside a cell is escaped.
    """

    def cell(value) -> str:
        if value is None:
            return missing
        if isinstance(value, bool | np.bool_):
            return (booleans[0] if value else booleans[1]) if booleans else str(bool(value))
        if isinstance(value, float | np.floating):
            return missing if not math.isfinite(float(value)) else format(float(value), floatfmt)
        return str(value).replace("|", "\\|")

    header = "| " + " | ".join(str(c) for c in frame.columns) + " |"
    rule = "|" + "|".join("---" for _ in frame.columns) + "|"
    body = ["| " + " | ".join(cell(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join([header, rule, *body])


def percent(x) -> str:
    """A relative change as ``+12.3 %``; ``""`` for ``None`` or a non-finite value."""
    return "" if x is None or not math.isfinite(float(x)) else f"{100 * float(x):+.1f} %"
