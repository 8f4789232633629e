"""A small Markdown table writer (no extra dependency), for generated reports."""

from __future__ import annotations

import math

import pandas as pd


def markdown_table(frame: pd.DataFrame, floatfmt: str = ".2f") -> str:
    """``frame`` as a GitHub Markdown table; floats formatted with ``floatfmt``, NaN shown as ``-``."""

    def cell(value) -> str:
        if isinstance(value, float):
            return "-" if math.isnan(value) else format(value, floatfmt)
        return str(value).replace("|", "\\|")

    header = "| " + " | ".join(str(c) for c in frame.columns) + " |"
    rule = "|" + "|".join("---" for _ in frame.columns) + "|"
    body = ["| " + " | ".join(cell(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join([header, rule, *body])


def percent(x) -> str:
    """A relative change as ``+12.3 %``; ``""`` for ``None`` or a non-finite value."""
    return "" if x is None or not math.isfinite(float(x)) else f"{100 * float(x):+.1f} %"
