"""Export: the selected zone policies as ONNX models in a zip (with manifest, README and the selection)."""

from __future__ import annotations

import json

import streamlit as st

from bsel.app.context import load_inputs
from bsel.app.frame import page_guard
from bsel.app.state import K_LAST_VALIDATION, get_options, session_dir
from bsel.app.ui import show_error
from bsel.app.uploads import safe_name
from bsel.app.views import current_selection
from bsel.selection.assignment import fixed_fraction


@st.cache_data(show_spinner="Exporting the policies to ONNX and checking them...", max_entries=8)
def _export_zip(
    library_key: tuple,
    selection_json: str,
    zones: tuple[str, ...],
    folder: str,
    _library,
    validation_json: str | None = None,
    unvalidated: bool = False,
) -> bytes:
    """The export zip's bytes (keyed by the selection's JSON, the zones and the validation report)."""
    import tempfile
    from pathlib import Path

    from bsel.workflows.export import export_picks

    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        out = Path(tmp) / "export.zip"
        export_picks(
            json.loads(selection_json),
            _library,
            out,
            zones=list(zones),
            validation=json.loads(validation_json) if validation_json else None,
            allow_unvalidated=unvalidated,
        )
        return out.read_bytes()


def _matching_validation(selection) -> dict | None:
    """The session's latest validation report when it validated this selection's policies, else ``None``."""
    report = st.session_state.get(K_LAST_VALIDATION)
    if not report:
        return None
    assignment = report.get("assignment") or {}
    same = all(assignment.get(z) == s.policy_id for z, s in selection.zones.items() if assignment.get(z) is not None)
    return report if same and any(assignment.values()) else None


def _shipped_text(shipped: dict | None, zone: str, picked: str) -> str:
    """What the zip holds for a zone: its pick (unvalidated), the validated policy, a constant, or nothing."""
    if shipped is None:
        return f"{picked} (not validated)"
    pid = shipped.get(zone)
    if pid is None:
        return "nothing: the building's own controller keeps the zone"
    fraction = fixed_fraction(pid)
    if fraction is not None:
        return f"a constant minimum fraction of {fraction:.2f} (refined in the model)"
    return pid if pid == picked else f"{pid} (refined in the model)"


def _render() -> None:
    st.title("Export")
    inputs = load_inputs()
    selection = current_selection(inputs, get_options())
    if selection is None:
        return
    st.markdown(
        "One ONNX model per zone maps the six raw state values to the zone's VAV minimum air-flow fraction "
        "(normalisation and the policy's action map inside the model); `manifest.json` lists zone, policy, action "
        "map, scores and options; "
        "`README.txt` shows how to run them with onnxruntime."
    )
    zones = st.multiselect("Zones to export", list(selection.zones), default=list(selection.zones), key="export_zones")
    if not zones:
        st.info("Choose at least one zone.")
        return
    text = selection.to_json()
    report = _matching_validation(selection)
    shipped = ((report or {}).get("guarded") or {}).get("assignment") or (report or {}).get("assignment")
    st.dataframe(
        [
            {
                "zone": z,
                "selected policy": selection.zones[z].policy_id,
                "what the zip holds": _shipped_text(shipped, z, selection.zones[z].policy_id),
            }
            for z in zones
        ],
        hide_index=True,
        width="stretch",
    )
    unvalidated = False
    if report is None:
        st.warning(
            "This selection has not been validated in EnergyPlus. Validate it first (the Validation page checks "
            "every zone's policy against the building's own controller and hands back the zones where it does "
            "not help), or confirm that you want to export it unchecked."
        )
        unvalidated = st.checkbox("Export without validation", value=False, key="export_unvalidated")
        if not unvalidated:
            return
    else:
        guarded = report.get("guarded") or {}
        verdict = (guarded or report).get("verdict") or {}
        kept = [z for z, p in (guarded.get("assignment") or report.get("assignment") or {}).items() if p and z in zones]
        validated = f"Validated {report.get('days')} day(s) from {report.get('start')}: {verdict.get('summary', '')}."
        if not kept:
            st.warning(f"{validated} Nothing to export: every zone stays with the building's own controller.")
            return
        st.success(
            f"{validated} The export holds the {len(kept)} zone(s) that keep a policy or a constant fraction; the "
            "others stay with the building's own controller."
        )
    validation_json = json.dumps(report) if report is not None else None
    wanted = (text, tuple(zones), validation_json, unvalidated)
    if st.button("Build the zip", type="primary") or st.session_state.get("export_ready") == wanted:
        try:
            data = _export_zip(
                inputs.library_key,
                text,
                tuple(zones),
                str(session_dir()),
                inputs.library,
                validation_json,
                unvalidated,
            )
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
