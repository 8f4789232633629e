"""Small UI pieces shared by the pages: friendly errors and a progress bar."""

from __future__ import annotations

import re

import streamlit as st

from bsel.errors import BselError

__all__ = ["ProgressBar", "error_message", "job_progress", "page_help", "show_error"]

#: A project document an error may name -> the help of the app that says the same (the app never sends an engineer
#: to a file of the source tree).
_DOC_HELP = {
    "LOG_FORMAT.md": "the 'Log format: the columns' help on the Logs page",
    "IMPORT.md": "the 'Trend exports and the point map' help on the Logs page",
}
_DOC_REF = re.compile(r"(?:docs/)?\b([A-Z][A-Z_]*\.md)\b(?: section [\d.]+| [\d]+(?:\.\d+)?)?")


def page_help(text: str) -> str:
    """``text`` with every reference to a project document (``docs/LOG_FORMAT.md``) replaced by the app's own
    help that covers it (the page's help where there is no such piece)."""
    return _DOC_REF.sub(lambda m: _DOC_HELP.get(m.group(1), "the help on this page"), text)


def error_message(exc: BaseException) -> str:
    """One line for the user: the error's own message (bsel errors are written for engineers) with references to
    project documents turned into the app's own help (:func:`page_help`), its type only when the message is
    empty."""
    text = str(exc).strip()
    if isinstance(exc, KeyError) and text.startswith(("'", '"')) and text.endswith(("'", '"')):
        text = text[1:-1]
    return page_help(text) or type(exc).__name__


def show_error(exc: BaseException, what: str | None = None) -> None:
    """``st.error`` with a readable message; never a traceback. An error bsel did not anticipate (not a
    :class:`bsel.errors.BselError`) also says so, with its type, so that it can be reported."""
    head = f"{what}: " if what else ""
    if isinstance(exc, BselError):
        st.error(f"{head}{error_message(exc)}")
        return
    st.error(f"{head}{error_message(exc)} (unexpected {type(exc).__name__}; please report it with the steps taken)")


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


@st.fragment(run_every=1.0)
def job_progress(jobs_root, job_id: str, what: str) -> None:
    """A background job's progress, polled once a second, with a button to stop it; the whole page is drawn
    again when the job ends (to show its result). ``what`` names the job, e.g. ``"Validation running"``."""
    from bsel.app.jobs import cancel_job, read_job

    status = read_job(jobs_root, job_id)
    if status.finished:
        st.rerun(scope="app")
    st.progress(status.fraction, text=f"{what}, {100 * status.fraction:.0f} % overall: {status.message}")
    if st.button("Stop it", key=f"stop_{job_id}"):
        cancel_job(jobs_root, job_id)
        st.rerun(scope="app")
