"""bsel, the Streamlit app: router and frame.

Run with ``streamlit run app.py``. This file only sets the page up, puts the session defaults in place (the
bundled B_Denver building, its sample log and the shipped policy library), draws the shared sidebar and routes
to the pages in ``pages/``; the pages are UI over :mod:`bsel` and :mod:`bsel.app`.
"""

from __future__ import annotations

import streamlit as st

from bsel.app.settings import AppSettings
from bsel.app.sidebar import render_sidebar
from bsel.app.state import init_session

st.set_page_config(page_title="bsel: policy selection for VAV zones", page_icon=":material/hvac:", layout="wide")

init_session(AppSettings.from_env())

PAGES = {
    "Start": [
        st.Page("pages/overview.py", title="Overview", icon=":material/home:", default=True),
    ],
    "Inputs": [
        st.Page("pages/building.py", title="Building", icon=":material/apartment:"),
        st.Page("pages/logs.py", title="Logs", icon=":material/table_chart:"),
    ],
    "Selection": [
        st.Page("pages/clusters.py", title="Clusters", icon=":material/bubble_chart:"),
        st.Page("pages/rankings.py", title="Rankings", icon=":material/leaderboard:"),
        st.Page("pages/selection.py", title="Selection", icon=":material/rule:"),
    ],
    "Deployment": [
        st.Page("pages/validation.py", title="Validation", icon=":material/science:"),
        st.Page("pages/finetune.py", title="Fine-tune", icon=":material/model_training:"),
        st.Page("pages/export.py", title="Export", icon=":material/download:"),
    ],
}

page = st.navigation(PAGES)
render_sidebar()
page.run()
