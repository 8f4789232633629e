"""Small UI pieces shared by the pages: friendly errors and a progress bar."""

from __future__ import annotations

import traceback

import streamlit as st

__all__ = ["ProgressBar", "error_message", "show_error"]


def error_message(exc: BaseException) -> str:
    """One line for the user: the error's own message (bsel errors are written for engineers), its type
    only when the message is empty."""
    text = str(exc).strip()
    if isinstance(exc, KeyError) and text.startswith(("'", '"')) and text.endswith(("'", '"')):
        text = text[1:-1]
    return text or type(exc).__name__


def show_error(exc: BaseException, what: str | None = None) -> None:
    """``st.error`` with a readable message, and the technical details folded away in an expander."""
    head = f"{what}: " if what else ""
    st.error(f"{head}{error_message(exc)}")
    with st.expander("Technical details"):
        st.code("".join(traceback.format_exception(type(exc), exc, exc.__traceback__)), language="text")


class ProgressBar:
    """A ``st.progress`` bar driven by ``progress(done, total, message)`` callbacks; removed by :meth:`close`."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.bar = st.progress(0.0, text=label)

    def __call__(self, done: float, total: float, message: str = "") -> None:
        frac = 0.0 if not total else max(0.0, min(1.0, done / total))
        self.bar.progress(frac, text=f"{self.label}: {message} ({int(done)}/{int(total)})" if total else self.label)

    def close(self) -> None:
        self.bar.empty()
