"""The frame every page runs in: :func:`page_guard` puts the session defaults and the shared sidebar in place and
turns an unexpected exception into a readable error (recorded under :data:`~bsel.app.state.K_PAGE_ERROR`)."""

from __future__ import annotations

import contextlib
import traceback
from collections.abc import Iterator

import streamlit as st

from bsel.app.settings import AppSettings
from bsel.app.sidebar import render_sidebar
from bsel.app.state import K_PAGE_ERROR, K_SETTINGS, init_session
from bsel.app.ui import error_message, show_error

__all__ = ["page_guard"]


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
    on its own, as ``AppTest.switch_page`` does, must not depend on that). The exception of the last run, if
    any, is kept in ``st.session_state[K_PAGE_ERROR]`` (``page, type, message, traceback``), so that a test can
    tell a page that failed from one that shows an expected error.
    """
    _ensure_frame()
    st.session_state.pop(K_PAGE_ERROR, None)
    try:
        init_session(AppSettings.from_env())
        yield
    except Exception as exc:  # noqa: BLE001 - the page must never show a raw traceback
        st.session_state[K_PAGE_ERROR] = {
            "page": page,
            "type": type(exc).__name__,
            "message": error_message(exc),
            "traceback": "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)),
        }
        show_error(exc, f"The {page} page hit an unexpected problem")
