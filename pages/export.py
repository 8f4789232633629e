"""Export: the selected zone policies as ONNX models in a zip (with manifest, README and the selection)."""

from __future__ import annotations

import json

import streamlit as st

from bsel.app.context import load_inputs
from bsel.app.export_view import export_table, matching_validation
from bsel.app.frame import page_guard
from bsel.app.labels import plain_verdict
from bsel.app.state import K_LAST_VALIDATION, get_options, session_dir
from bsel.app.ui import show_error
from bsel.app.uploads import safe_name
from bsel.app.views import current_selection
from bsel.selection.export import export_plan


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


def _meta(inputs) -> dict[str, dict]:
    """Policy id -> its library manifest row (for the plain label)."""
    m = inputs.library.manifest
    return {str(r["policy_id"]): r for r in m.to_dict("records")}


def _render() -> None:
    st.title("Export")
    inputs = load_inputs()
    selection = current_selection(inputs, get_options())
    if selection is None:
        return
    st.markdown(
        "One ONNX model per zone maps the six raw state values to the zone's VAV minimum air-flow fraction "
        "(normalisation, the policy's action map and the zone's ventilation floor inside the model); "
        "`manifest.json` lists zone, policy, floor, scores and options; `README.txt` shows how to run them with "
        "onnxruntime. Zones that go back to the building's own controller have no model in the zip."
    )
    zones = st.multiselect("Zones to export", list(selection.zones), default=list(selection.zones), key="export_zones")
    if not zones:
        st.info("Choose at least one zone.")
        return
    text = selection.to_json()
    report = matching_validation(
        st.session_state.get(K_LAST_VALIDATION), {z: s.policy_id for z, s in selection.zones.items()}
    )
    try:
        plan = export_plan(selection, validation=report, allow_unvalidated=report is None, zones=zones)
    except ValueError as exc:
        show_error(exc, "This validation cannot be exported")
        return
    st.dataframe(
        export_table(plan, _meta(inputs), validated=report is not None),
        hide_index=True,
        width="stretch",
        key="export_table",
    )
    kept = [row["zone"] for row in plan if row["exported"]]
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
        verdict = (report.get("guarded") or report).get("verdict") or {}
        summary = plain_verdict(str(verdict.get("summary", "")))
        validated = f"Validated {report.get('days')} day(s) from {report.get('start')}: {summary}."
        if not kept:
            st.warning(f"{validated} Nothing to export: every zone goes back to the building's own controller.")
            return
        back = len(plan) - len(kept)
        st.success(
            f"{validated} The zip holds {len(kept)} of the {len(plan)} zone(s) in the table (a policy or a constant "
            f"fraction each)" + (f"; {back} go back to the building's own controller." if back else ".")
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
            f"Download the policies zip ({len(data) / 1024:.0f} kB, {len(kept)} zone model(s))",
            data,
            file_name=safe_name(f"bsel_policies_{inputs.building.label}.zip"),
            mime="application/zip",
            type="primary",
        )


with page_guard("Export"):
    _render()
