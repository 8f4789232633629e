"""Export: the selected zone policies as ONNX models in a zip (with manifest, README and the selection)."""

from __future__ import annotations

import json

import streamlit as st

from bsel.app.context import load_inputs
from bsel.app.frame import page_guard
from bsel.app.state import get_options, session_dir
from bsel.app.ui import show_error
from bsel.app.uploads import safe_name
from bsel.app.views import current_selection


@st.cache_data(show_spinner="Exporting the policies to ONNX and checking them...", max_entries=8)
def _export_zip(library_key: tuple, selection_json: str, zones: tuple[str, ...], folder: str, _library) -> bytes:
    """The export zip's bytes (keyed by the selection's JSON and the zones)."""
    import tempfile
    from pathlib import Path

    from bsel.selection import export_selection

    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        out = Path(tmp) / "export.zip"
        export_selection(json.loads(selection_json), _library, out, zones=list(zones))
        return out.read_bytes()


def _render() -> None:
    st.title("Export")
    inputs = load_inputs()
    selection = current_selection(inputs, get_options())
    if selection is None:
        return
    st.markdown(
        "One ONNX model per zone maps the six raw state values to the zone's VAV minimum air-flow fraction "
        "(normalisation and squashing inside the model); `manifest.json` lists zone, policy, scores and options; "
        "`README.txt` shows how to run them with onnxruntime."
    )
    zones = st.multiselect("Zones to export", list(selection.zones), default=list(selection.zones), key="export_zones")
    if not zones:
        st.info("Choose at least one zone.")
        return
    st.dataframe(
        [{"zone": z, "policy_id": selection.zones[z].policy_id} for z in zones], hide_index=True, width="stretch"
    )
    text = selection.to_json()
    wanted = (text, tuple(zones))
    if st.button("Build the zip", type="primary") or st.session_state.get("export_ready") == wanted:
        try:
            data = _export_zip(inputs.library_key, text, tuple(zones), str(session_dir()), inputs.library)
        except Exception as exc:  # noqa: BLE001
            show_error(exc, "The export failed")
            return
        st.session_state["export_ready"] = wanted
        st.download_button(
            f"Download the policies zip ({len(data) / 1024:.0f} kB)",
            data,
            file_name=safe_name(f"bsel_policies_{inputs.building.label}.zip"),
            mime="application/zip",
            type="primary",
        )


with page_guard("Export"):
    _render()
