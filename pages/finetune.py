"""Fine-tune: train the selected policies on in the building's model for a few episodes, next to the reference
methods with the same budget, in the background with progress; the curves against the building's controller and
the best fixed fraction; the guard on the result; download of the fine-tuned policies."""

from __future__ import annotations

import datetime as dt

import streamlit as st

from bsel.app.context import load_inputs
from bsel.app.export_view import matching_validation
from bsel.app.frame import page_guard
from bsel.app.jobs import read_job, start_job
from bsel.app.labels import plain_verdict
from bsel.app.retraining import METHOD_LABELS, finetune_verdict, retraining_figure, summary_frame
from bsel.app.state import K_LAST_VALIDATION, get_options, get_settings, selection_library_folders
from bsel.app.ui import job_progress, show_error
from bsel.app.views import current_selection
from bsel.objective import OBJECTIVE_LABELS
from bsel.selection.assignment import is_library_id

_JOB = "bsel_finetune_job"
_REFERENCES = ("marl", "ws-ma", "sarl", "ws-sa")


def _jobs_root():
    return get_settings().store_path.parent / "jobs"


def _assignment(selection) -> tuple[dict, str]:
    """The assignment to fine-tune and where it comes from: the guarded one of the session's latest validation
    of this selection, else the selection as picked."""
    report = matching_validation(
        st.session_state.get(K_LAST_VALIDATION), {z: s.policy_id for z, s in selection.zones.items()}
    )
    if report and report.get("guarded"):
        return dict(report["guarded"]["assignment"]), "the guarded assignment of your latest validation"
    return (
        selection.assignment(),
        "the selection as picked (not validated yet: validate it first to start from the guarded one)",
    )


def _launch_form(inputs, selection) -> None:
    assignment, source = _assignment(selection)
    assignment = {z: (p if is_library_id(p) else None) for z, p in assignment.items()}  # constants: not trainable
    kept = sorted(z for z, p in assignment.items() if p)
    st.write(
        f"Starting point: {source}; {len(kept)} zone(s) with a library policy, the others keep the building's "
        "controller while they train."
    )
    if not kept:
        st.warning(
            "No zone keeps a library policy there, so there is nothing to fine-tune from it. Fine-tuning in the "
            "building may still make the picked policies help; the result is checked against the building's "
            "controller again."
        )
        if not st.toggle("Fine-tune the selection as picked", key="finetune_from_pick"):
            return
        assignment = selection.assignment()
        kept = sorted(z for z, p in assignment.items() if p)
    logs = inputs.logs
    with st.form("finetune_form"):
        c = st.columns(4)
        start = c[0].date_input(
            "First day", value=dt.date(2017, 1, 2), min_value=dt.date(2017, 1, 1), max_value=dt.date(2017, 12, 31)
        )
        days = c[1].number_input("Days per episode", 1, 31, 7)
        episodes = c[2].number_input("Training episodes", 1, 200, 5)
        seed = c[3].number_input("Seed", 0, 10_000, 0)
        references = st.multiselect(
            "Train these references with the same budget",
            _REFERENCES,
            default=["marl"],
            format_func=lambda m: METHOD_LABELS[m],
            help="The methods cloned from the logs imitate the building's own controller from the loaded logs first.",
        )
        submitted = st.form_submit_button("Launch the fine-tuning", type="primary")
    if not submitted:
        return
    if any(m.startswith("ws-") for m in references) and logs is None:
        st.error("The references cloned from the logs need logs: load them on the Logs page.")
        return
    settings = get_settings()
    out_dir = settings.store_path.parent / "finetune" / dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out_dir.mkdir(parents=True, exist_ok=True)
    logs_path = None
    if logs is not None:
        logs_path = out_dir / "logs.csv"
        logs.to_csv(logs_path)
    params = {
        **inputs.building.task_params(),
        "selection": selection.to_dict(),
        "assignment": assignment,
        "library_folders": selection_library_folders(selection, settings),
        "store_path": str(settings.store_path),
        "out_dir": str(out_dir),
        "start": f"{start.month:02d}-{start.day:02d}",
        "days": int(days),
        "episodes": int(episodes),
        "seed": int(seed),
        "methods": ["transfer", *references],
        "objective": get_options().reward,
        "logs_path": str(logs_path) if logs_path else None,
    }
    try:
        st.session_state[_JOB] = start_job(_jobs_root(), "finetune", params)
    except Exception as exc:  # noqa: BLE001
        show_error(exc, "The fine-tuning could not be started")
        return
    st.rerun()


def _show_result(result: dict) -> None:
    st.plotly_chart(retraining_figure(result), width="stretch")
    st.dataframe(summary_frame(result), hide_index=True, width="stretch")
    st.caption(
        "Objective cost: the HVAC energy of every carrier plus the comfort penalty, in kWh-equivalent; lower is "
        "better. Each episode is followed by a simulation of the policies as they would be deployed then."
    )
    checked = result.get("validation")
    if not checked:
        return
    guarded = checked.get("guarded") or {}
    verdict = guarded.get("verdict") or checked.get("verdict") or {}
    st.caption(
        "Fine-tuned policies against the building's controller, with the guard: "
        + plain_verdict(str(verdict.get("summary", "")))
        + "."
    )
    improved, why = finetune_verdict(result)
    if improved:
        st.success(f"An improvement by the rule above: {why}.")
        _download(result)
        return
    st.warning(f"Not an improvement by the rule above: {why}. Keep the building's own controller.")
    if st.checkbox(
        "Export anyway: I know these policies fail the rule above", value=False, key="finetune_export_anyway"
    ):
        _download(result, anyway=True)


def _download(result: dict, anyway: bool = False) -> None:
    import tempfile
    from pathlib import Path

    from bsel.policies import PolicyLibrary
    from bsel.workflows.export import export_picks

    folder = Path(result["transfer_folder"])
    target = folder / "export.zip"
    try:
        if not target.exists():
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                out = Path(tmp) / "export.zip"
                export_picks(result["selection"], PolicyLibrary.load(folder), out, validation=result["validation"])
                out.replace(target)
    except Exception as exc:  # noqa: BLE001
        show_error(exc, "The fine-tuned policies could not be exported")
        return
    st.download_button(
        "Download the fine-tuned policies (ONNX, guarded"
        + (", not an improvement by the rule above)" if anyway else ")"),
        target.read_bytes(),
        file_name="bsel_finetuned_policies.zip",
        mime="application/zip",
    )


def _render() -> None:
    st.title("Fine-tune")
    st.write(
        "Train the selected policies on in this building's model for a few simulated episodes, under the chosen "
        f"objective ({OBJECTIVE_LABELS.get(get_options().reward, get_options().reward)}), next to reference agents "
        "trained with the same budget. The building's own controller and the best fixed minimum fraction are shown "
        "as flat lines: a fine-tuned policy is worth deploying only below both."
    )
    inputs = load_inputs()
    selection = current_selection(inputs, get_options())
    if selection is None:
        st.info("Run a selection first (Selection page).")
        return
    job_id = st.session_state.get(_JOB)
    status = None
    if job_id:
        try:
            status = read_job(_jobs_root(), job_id)
        except FileNotFoundError:
            st.session_state.pop(_JOB, None)
    if status is not None and not status.finished:
        job_progress(_jobs_root(), job_id, "Fine-tuning")
        return
    if status is not None and status.state == "failed":
        st.error(f"The fine-tuning failed: {status.error}")
    elif status is not None:
        _show_result(status.result or {})
    with st.expander("Launch a fine-tuning run", expanded=status is None):
        _launch_form(inputs, selection)


with page_guard("Fine-tune"):
    _render()
