"""Small UI pieces shared by the pages: friendly errors and a progress bar."""

from __future__ import annotations

import contextlib
import traceback
from collections.abc import Iterator

import streamlit as st

__all__ = ["ProgressBar", "error_message", "page_guard", "show_error"]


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


def _ensure_frame() -> None:
    """Make sure the page is shown inside the frame of ``app.py``.

    Streamlit quirk (1.68): with a ``pages/`` folder next to the entry point, a run that starts before any
    ``st.navigation`` call in the process runs ``pages/<page>.py`` in the legacy ``pages/``-folder mode, without
    ``app.py`` (no shared sidebar, the legacy page list). That happens to the first request of a fresh server
    when it is a sub-page URL (e.g. ``/logs``), and to every run of ``AppTest`` (it resets the mode). The legacy
    mode is switched off here; a fresh session then reruns, and the rerun executes ``app.py``, whose
    ``st.navigation`` resolves the same URL to the same page. A session that already ran (so has widget values
    a rerun would drop) draws the shared sidebar here instead.
    """
    from streamlit.runtime.pages_manager import PagesManager

    if not PagesManager.uses_pages_directory:
        return
    from bsel.app.settings import AppSettings
    from bsel.app.sidebar import render_sidebar
    from bsel.app.state import K_SETTINGS, init_session

    PagesManager.uses_pages_directory = False
    if K_SETTINGS not in st.session_state:
        st.rerun()
    init_session(AppSettings.from_env())
    render_sidebar()


@contextlib.contextmanager
def page_guard(page: str) -> Iterator[None]:
    """Run a page body; an unexpected exception becomes an ``st.error`` instead of a traceback.

    Streamlit's own control flow (rerun, stop, page switch) derives from ``BaseException`` and passes through.
    The session defaults are put in place first (idempotent; ``app.py`` normally did it already, but a page run
    on its own, as ``AppTest.switch_page`` does, must not depend on that).
    """
    _ensure_frame()
    try:
        from bsel.app.settings import AppSettings
        from bsel.app.state import init_session

        init_session(AppSettings.from_env())
        yield
    except Exception as exc:  # noqa: BLE001 - the page must never show a raw traceback
        show_error(exc, f"The {page} page hit an unexpected problem")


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
