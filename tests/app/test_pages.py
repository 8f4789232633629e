"""Every page of the Streamlit app under AppTest: the default flow, an uploaded CSV, invalid uploads, the
options form, the stored validation results, the export; plus the job runner and the upload helpers.

The app runs on a tiny seeded library (30 random policies in the real format) and a temporary results store;
Streamlit's caches are per process, so the default flow is computed once for the whole module.
"""

from __future__ import annotations

import datetime as dt
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from streamlit.testing.v1 import AppTest

from bsel.app.jobs import cancel_job, list_jobs, read_job, start_job
from bsel.app.state import K_PAGE_ERROR
from bsel.app.tasks import PhaseProgress
from bsel.app.uploads import UploadError, check_log_uploads, safe_name, save_upload
from tests.app import ZONES

ROOT = Path(__file__).resolve().parents[2]
APP = str(ROOT / "app.py")
SAMPLE = ROOT / "sample_logs" / "B_Denver_jan.csv"
PAGES = ("building", "logs", "clusters", "rankings", "selection", "validation", "finetune", "export")
TIMEOUT = 240


@pytest.fixture(scope="module")
def env(app_env):
    """The app's environment for this module (``tests/app/conftest.py``)."""
    return app_env


def _app() -> AppTest:
    return AppTest.from_file(APP, default_timeout=TIMEOUT)


def _no_crash(at: AppTest, where: str) -> None:
    """No page failed: no exception reached Streamlit, and page_guard (which turns an exception into an error
    message, so that ``at.exception`` stays empty) recorded none. Expected errors (a refused upload) may show."""
    assert not at.exception, f"{where}: {[e.value for e in at.exception]}"
    crash = at.session_state.get(K_PAGE_ERROR)
    assert crash is None, f"{where}: the {crash['page']} page failed:\n{crash['traceback']}"


def _clean(at: AppTest, where: str) -> None:
    _no_crash(at, where)
    assert not at.error, f"{where}: {[e.value for e in at.error]}"


def _subset_csv(zones: tuple[str, ...], days: int = 4) -> bytes:
    frame = pd.read_csv(SAMPLE)
    keep = frame["zone"].isin(zones) & (
        pd.to_datetime(frame["timestamp"]) < pd.Timestamp("2017-01-01") + pd.Timedelta(days=days)
    )
    return frame[keep].to_csv(index=False).encode()


def _texts(at: AppTest) -> str:
    parts = [m.value for m in at.markdown] + [s.value for s in at.subheader] + [c.value for c in at.caption]
    return "\n".join(str(p) for p in parts)


# ---------------------------------------------------------------------------------------------------- defaults


@pytest.mark.slow
def test_default_flow_every_page(env):
    at = _app()
    at.run()
    _clean(at, "overview")
    side = "\n".join(m.value for m in at.sidebar.markdown)  # the frame of app.py: sidebar of a fresh session
    assert "B_Denver" in side and "B_Denver_jan.csv" in side and "30 policies" in side
    # the selection, then every method's rankings, are computed in the background: the page shows what is ready
    # and a progress bar, then the assignment, then the methods' table
    deadline = time.time() + TIMEOUT
    seen = set()
    while len(at.dataframe) < 2 and time.time() < deadline:
        bars = [p.proto.text for p in at.get("progress")]
        assert any("in the background" in b for b in bars), bars
        seen |= {b.split(":")[0] for b in bars}
        time.sleep(0.5)
        at.run()
        _clean(at, "overview, work in the background")
    assert "Selected policy per zone" in _texts(at)
    assert len(at.dataframe) >= 2  # assignment + best policy per method
    assert "Selecting a policy per zone in the background" in seen
    assignment = at.dataframe[0].value
    assert sorted(assignment["zone"]) == sorted(ZONES)
    assert assignment["policy_id"].str.startswith("tiny/").all()
    for page in PAGES:
        at.switch_page(f"pages/{page}.py").run()
        _clean(at, page)


def test_rankings_page_shows_methods_and_agreement(env):
    at = _app()
    at.switch_page("pages/rankings.py").run()
    _clean(at, "rankings")
    side_by_side = at.dataframe[0].value
    for label in ("GK rank", "SNIP* rank", "IPW rank", "SNIPW rank", "GN* rank"):
        assert label in side_by_side.columns
    assert len(side_by_side) == 30
    assert any("Diagnostics" in s.value for s in at.subheader)
    assert any("ground truth" in i.value.lower() for i in at.info)


def test_rankings_page_says_cannot_rank_marks_the_pick_and_explains_the_names(env):
    """On logs without exploration IPW and SNIPW give every policy the same score: their rank columns say
    "cannot rank" (no made-up order) and the strip chart leaves them out; the zone's pick is "selected", the rest
    "other"; policies carry a plain label beside their id; the glossary names every method; the ground-truth
    notice says the app does not simulate it (no promise it cannot keep); the evidence column speaks only
    "supported" / "weak"."""
    import json

    at = _app()
    at.switch_page("pages/rankings.py").run()
    _clean(at, "rankings")
    table = _frame(at, "GK rank")
    tied = [m for m in ("GK", "SNIP*", "IPW", "SNIPW", "GN*") if table[f"{m} score"].nunique() <= 1]
    assert {"IPW", "SNIPW"} <= set(tied), tied  # the sample log holds the building's own constant minimum
    for m in tied:
        assert (table[f"{m} rank"] == "cannot rank (all scores equal)").all()
    ranked = [m for m in ("GK", "SNIP*", "GN*") if m not in tied]
    assert ranked and all(table[f"{m} rank"].dropna().astype(int).between(1, 30).all() for m in ranked)
    assert table["policy"].str.contains("trained for").all() and table["policy_id"].str.startswith("tiny/").all()
    strip = next(json.loads(c.proto.spec) for c in at.get("plotly_chart") if "rankings_strip" in c.proto.id)
    assert {t["name"] for t in strip["data"]} == {"selected", "other"}
    assert not {t for tr in strip["data"] for t in tr["x"]} & set(tied)
    text = _all_text(at)
    for name in ("GK", "SNIP*", "IPW", "SNIPW", "ESS", "step 3", "step 5"):
        assert f"**{name}**" in text
    assert "The app does not simulate it" in text and "Spearman and Regret@k appear here" not in text
    assert set(_frame(at, "why weak")["evidence"]) <= {"supported", "weak"}


def test_app_rankings_agree_with_bsel_rank(env):
    """The Rankings page's table is what ``bsel rank`` computes (:func:`bsel.selection.rank_all` with the
    config the command builds from ``--reward`` and ``--seed``), method by method, ranks and ties included."""
    from bsel.app.context import Inputs
    from bsel.app.engine import compute_rankings, methods
    from bsel.app.settings import AppSettings
    from bsel.app.state import BuildingChoice, LogsChoice, SelectionOptions
    from bsel.app.uploads import LogSource, file_digest
    from bsel.logs import load_logs
    from bsel.policies import PolicyLibrary
    from bsel.selection import SelectionConfig, rank_all

    zones = ["Core_mid", "Perimeter_top_ZN_2"]
    settings = AppSettings.from_env()
    library = PolicyLibrary.load(settings.library_dir)
    logs = load_logs(SAMPLE, zones=ZONES)
    source = LogSource(SAMPLE.name, str(SAMPLE), file_digest(SAMPLE.read_bytes()))
    inputs = Inputs(settings, BuildingChoice(), LogsChoice((source,)), logs=logs, library=library)
    options = SelectionOptions(reward="heating+cooling", seed=3)
    app = compute_rankings(inputs, options, zones=zones)
    assert list(dict.fromkeys(app["method"])) == list(methods())
    config = SelectionConfig(reward=options.reward, seed=options.seed)  # as `bsel rank --reward --seed` builds it
    for method in methods():
        cli = rank_all(library, logs, method, config, zones=zones)
        ours = app[app["method"] == method].reset_index(drop=True)
        pd.testing.assert_frame_equal(ours, cli)
        assert (ours.groupby("zone")["rank"].nunique() == len(library)).all()  # unique ranks, ties included


def test_clusters_page(env):
    at = _app()
    at.switch_page("pages/clusters.py").run()
    _clean(at, "clusters")
    labels = [m.label for m in at.metric]
    assert "Clusters k" in labels and "Kept cluster" in labels
    at.selectbox(key="clusters_zone").set_value("Core_top").run()
    _clean(at, "clusters, another zone")


def test_rankings_against_ground_truth(env):
    """Ground truth of other weights under the library's ids (a retrained library) is not used, only a notice;
    the values of the loaded library's own weights give the metrics."""
    from bsel.app.loaders import store_ground_truth, store_ground_truth_settings
    from bsel.policies import PolicyLibrary
    from bsel.store import ResultsStore

    library = PolicyLibrary.load(env / "library")

    def rows(digests) -> pd.DataFrame:
        return pd.DataFrame(
            {
                "building": "B_Denver",
                "period_start": "01-01",
                "days": 14,
                "protocol": "all-zones",
                "reward": "site",
                "policy_id": pid,
                "policy_digest": digest,
                "zone": zone,
                "value": -float(i),
            }
            for zone in ZONES
            for i, (pid, digest) in enumerate(zip(library.ids, digests, strict=True))
        )

    store = ResultsStore(env / "results" / "bsel.duckdb")
    store.put_ground_truth(rows([f"old-weights-{i}" for i in range(len(library))]))
    store_ground_truth_settings.clear()  # store reads are cached for a few seconds
    at = _app()
    at.switch_page("pages/rankings.py").run()
    _clean(at, "rankings with ground truth of other weights")
    assert any("other weights" in i.value for i in at.info)
    assert not [d for d in at.dataframe if "spearman" in d.value.columns]

    store.put_ground_truth(rows(library.policy_digests))
    store_ground_truth_settings.clear()
    store_ground_truth.clear()
    at = _app()
    at.switch_page("pages/rankings.py").run()
    _clean(at, "rankings with ground truth")
    assert not any("other weights" in i.value for i in at.info)
    means = [d.value for d in at.dataframe if "spearman" in d.value.columns]
    assert means and {"GK", "SNIP*", "IPW", "SNIPW", "GN*"} <= set(means[0]["method"])
    assert {"regret@1", "regret@5"} <= set(means[0].columns)
    finite = means[0]["spearman"].dropna()  # NaN: a method that ties every policy (IPW on constant logs)
    assert len(finite) >= 2 and finite.between(-1, 1).all()


def test_no_library_yet_is_a_notice(env, monkeypatch, tmp_path):
    monkeypatch.setenv("BSEL_LIBRARY_DIR", str(tmp_path / "still_training"))
    at = _app()
    at.run()
    _clean(at, "overview without a library")
    assert any("no policy library" in i.value for i in at.info)
    for page in ("rankings", "selection", "export"):
        at.switch_page(f"pages/{page}.py").run()
        _clean(at, f"{page} without a library")


# ---------------------------------------------------------------------------------------------------- uploads


def test_uploaded_csv_is_used_by_every_page(env):
    at = _app()
    at.switch_page("pages/logs.py").run()
    _clean(at, "logs")
    zones = ("Core_mid", "Perimeter_top_ZN_2")
    at.file_uploader(key="log_upload").set_value(("my_bms_export.csv", _subset_csv(zones), "text/csv"))
    at.run()
    at.button[0].click().run()  # "Use these logs"
    _clean(at, "after upload")
    assert any("my_bms_export.csv" in s.value for s in at.success)
    assert at.metric[0].value == "2"  # zones
    assert at.session_state["bsel_logs"].label == "my_bms_export.csv"
    for page in ("selection", "clusters", "rankings", "validation", "export", "overview"):
        at.switch_page(f"pages/{page}.py").run()
        _clean(at, f"{page} with uploaded logs")
    at.switch_page("pages/selection.py").run()
    assert sorted(at.dataframe[0].value["zone"]) == sorted(zones)


def test_several_csvs_are_joined(env):
    at = _app()
    at.switch_page("pages/logs.py").run()
    files = [
        ("zone_a.csv", _subset_csv(("Core_bottom",), days=2), "text/csv"),
        ("zone_b.csv", _subset_csv(("Core_top",), days=2), "text/csv"),
    ]
    at.file_uploader(key="log_upload").set_value(files).run()
    at.button[0].click().run()
    _clean(at, "two files")
    assert at.metric[0].value == "2"


def test_invalid_csv_shows_file_row_and_column(env):
    text = _subset_csv(("Core_bottom",), days=1).decode().splitlines()
    cells = text[4].split(",")
    header = text[0].split(",")
    cells[header.index("zone_rh_pct")] = "104.2"
    text[4] = ",".join(cells)
    at = _app()
    at.switch_page("pages/logs.py").run()
    at.file_uploader(key="log_upload").set_value(("broken.csv", "\n".join(text).encode(), "text/csv")).run()
    at.button[0].click().run()
    _no_crash(at, "refused upload")
    assert len(at.error) == 1
    message = at.error[0].value
    assert "broken.csv" in message and "line 5" in message and "zone_rh_pct" in message
    issues = at.dataframe[0].value
    assert list(issues.columns) == ["file", "row", "column", "message"]
    assert issues.iloc[0][["file", "row", "column"]].tolist() == ["broken.csv", 5, "zone_rh_pct"]
    # the session keeps its previous (valid) logs
    assert at.session_state["bsel_logs"].label == "sample B_Denver_jan.csv"


def test_logs_of_another_building_are_refused(env):
    frame = pd.read_csv(ROOT / "sample_logs" / "C_jan.csv", nrows=200)
    at = _app()
    at.switch_page("pages/logs.py").run()
    at.file_uploader(key="log_upload").set_value(("school.csv", frame.to_csv(index=False).encode(), "text/csv")).run()
    at.button[0].click().run()
    _no_crash(at, "refused upload")
    assert at.error and "school.csv" in at.error[0].value


def test_oversized_csv_is_refused(env, monkeypatch):
    monkeypatch.setenv("BSEL_MAX_CSV_MB", "0.001")
    at = _app()
    at.switch_page("pages/logs.py").run()
    at.file_uploader(key="log_upload").set_value(("big.csv", _subset_csv(("Core_bottom",), days=1), "text/csv")).run()
    at.button[0].click().run()
    _no_crash(at, "refused upload")
    assert at.error and "big.csv" in at.error[0].value and "MB" in at.dataframe[0].value["message"].iloc[0]


def test_invalid_model_upload_shows_error(env):
    at = _app()
    at.switch_page("pages/building.py").run()
    at.radio(key="building_mode").set_value("Upload a model").run()
    at.file_uploader(key="model_upload").set_value(("office.epJSON", b'{"Version": {}}', "application/json"))
    at.file_uploader(key="weather_upload").set_value(("site.epw", b"LOCATION,x\n", "text/plain"))
    at.run()
    at.button[0].click().run()
    _no_crash(at, "refused upload")
    assert at.error and "office.epJSON" in at.error[0].value
    assert at.session_state["bsel_building"].ident == "B_Denver"  # building unchanged


def test_custom_model_upload_then_logs(env):
    from bsel.buildings import get_building

    spec = get_building("B_Denver")
    at = _app()
    at.switch_page("pages/building.py").run()
    at.radio(key="building_mode").set_value("Upload a model").run()
    at.file_uploader(key="model_upload").set_value(("my_office.idf", spec.model_path.read_bytes(), "text/plain"))
    at.file_uploader(key="weather_upload").set_value(("my_site.epw", spec.weather_path.read_bytes(), "text/plain"))
    at.run()
    [b for b in at.button if b.label == "Use this building"][0].click().run()
    _clean(at, "custom building")
    assert (
        at.session_state["bsel_building"].ident
        == "custom:" + at.session_state["bsel_building"].model_path.split("/")[-1]
    )
    assert at.metric[0].value == "15"
    at.switch_page("pages/selection.py").run()  # no logs yet for a custom building: a notice, no error
    _clean(at, "selection without logs")
    assert any("no logs" in i.value for i in at.info)
    at.switch_page("pages/logs.py").run()
    at.file_uploader(key="log_upload").set_value(("mine.csv", _subset_csv(("Core_top",), days=2), "text/csv")).run()
    at.button[0].click().run()
    _clean(at, "logs of the custom building")
    at.switch_page("pages/selection.py").run()
    _clean(at, "selection on the custom building")
    assert at.dataframe[0].value["zone"].tolist() == ["Core_top"]


def test_bundled_building_switch(env):
    at = _app()
    at.switch_page("pages/building.py").run()
    at.selectbox(key="building_key_select").set_value("B_SF").run()
    _clean(at, "B_SF")
    assert at.session_state["bsel_building"].ident == "B_SF"
    assert at.session_state["bsel_logs"].label == "sample B_SF_jan.csv"
    assert at.metric[0].value == "15"


# ---------------------------------------------------------------------------------------------------- options


def _selection_page_on_core_mid() -> AppTest:
    """The Selection page on three days of Core_mid's logs (uploaded), drawn without errors."""
    at = _app()
    at.switch_page("pages/logs.py").run()
    at.file_uploader(key="log_upload").set_value(("one.csv", _subset_csv(("Core_mid",), days=3), "text/csv")).run()
    at.button[0].click().run()
    at.switch_page("pages/selection.py").run()
    _clean(at, "selection")
    return at


def test_selection_options_form(env):
    at = _selection_page_on_core_mid()
    at.selectbox[0].set_value("ipw")  # step-3 method
    at.radio[0].set_value("heating+cooling")
    at.number_input[1].set_value(7)  # seed
    at.button[0].click().run()  # Run selection (form submit)
    _clean(at, "selection with options")
    caption = "\n".join(c.value for c in at.caption)
    assert "IPW then SNIP*" in caption and "Reheat + air-loop cooling energy" in caption and "seed 7" in caption
    assert at.dataframe[0].value["zone"].tolist() == ["Core_mid"]
    saves = [b for b in at.button if b.label == "Save to the results store"]
    saves[0].click().run()
    assert any("Saved as selection" in s.value for s in at.success)


def test_selection_anchored_at_a_fixed_fraction(env):
    """The anchor field: a value below the action range is refused in words; 0.3 picks, in every zone, the policy
    acting most like 0.3, and the page says so."""
    at = _selection_page_on_core_mid()
    anchor = next(n for n in at.number_input if n.label.startswith("Act like a fixed fraction"))
    anchor.set_value(0.05)
    at.button[0].click().run()
    _no_crash(at, "anchor 0.05")
    assert any("not 0.05" in e.value for e in at.error)
    anchor = next(n for n in at.number_input if n.label.startswith("Act like a fixed fraction"))
    anchor.set_value(0.3)
    at.button[0].click().run()
    _clean(at, "anchor 0.3")
    caption = "\n".join(c.value for c in at.caption)
    assert "acting most like the fixed fraction 0.3 (anchored)" in caption
    table = at.dataframe[0].value
    distance = table["mean distance of its actions from 0.3"]
    assert table["zone"].tolist() == ["Core_mid"] and (distance >= 0).all()
    # the Overview says so once its background work (the selection, then the rankings) has drawn the assignment
    at.switch_page("pages/overview.py").run()
    deadline = time.time() + TIMEOUT
    while len(at.dataframe) < 2 and time.time() < deadline:
        time.sleep(0.5)
        at.run()
        _clean(at, "overview, anchored")
    overview = "\n".join(c.value for c in at.caption)
    assert "Anchored: each zone gets the library policy acting most like the fixed fraction 0.3" in overview


def test_export_builds_a_zip(env):
    at = _app()
    at.switch_page("pages/logs.py").run()
    at.file_uploader(key="log_upload").set_value(("one.csv", _subset_csv(("Core_top",), days=3), "text/csv")).run()
    at.button[0].click().run()
    at.switch_page("pages/export.py").run()
    _clean(at, "export")
    # an unvalidated pick is not handed out without an explicit confirmation
    assert any("has not been validated" in w.value for w in at.warning)
    assert not [b for b in at.button if b.label == "Build the zip"]
    at.checkbox(key="export_unvalidated").check().run()
    _clean(at, "export confirmed")
    [b for b in at.button if b.label == "Build the zip"][0].click().run()
    _clean(at, "export zip")
    assert at.get("download_button"), "no download button after building the zip"


# ---------------------------------------------------------------------------------------------------- validation


def _store_validation(store_path: Path) -> str:
    from bsel.store import ResultsStore

    store = ResultsStore(store_path)
    group = "val-test"
    ts = pd.date_range("2017-01-01", periods=96, freq="15min")
    for controller, scale in (("default", 1.0), ("selected", 0.8)):
        run = store.start_run("validation", "B_Denver", controller, {"start": "01-01", "days": 1}, group_id=group)
        kpis = {
            "total_kwh": 100 * scale,
            "gas_kwh": 60 * scale,
            "hvac_electricity_kwh": 40 * scale,
            "district_heating_kwh": 0.0,
            "district_cooling_kwh": 0.0,
            "other_fuels_kwh": 0.0,
            "discomfort_kh": 1.0,
            "hours_outside_1k": 0.5,
            "reheat_kwh": 50 * scale,
            "cooling_kwh": 10,
            "fan_kwh": 5,
            "floor_area_m2": 1000.0,
            "total_kwh_m2": 0.1 * scale,
        }
        zones = pd.DataFrame(
            {"zone": list(ZONES[:2]), "reheat_kwh": [10 * scale, 12 * scale], "discomfort_kh": [0.5, 0.5]}
        )
        series = pd.DataFrame(
            {
                "timestamp": np.tile(ts, 2),
                "zone": np.repeat(list(ZONES[:2]), 96),
                "action": 0.3 * scale,
                "zone_temp_c": 21.0,
                "reheat_kwh": 0.1 * scale,
                "cooling_kwh": 0.0,
                "fan_kwh": 0.01,
                "hvac_kwh": 100 * scale / 192,  # the zones' step shares add up to total_kwh
            }
        )
        store.finish_run(run, kpis, zones, series)
    return group


def test_validation_page_reads_the_store(env):
    _store_validation(env / "results" / "bsel.duckdb")
    at = _app()
    at.switch_page("pages/validation.py").run()
    _clean(at, "validation with a stored run")
    assert any("Improvement" in s.value for s in at.success)
    kpi = at.dataframe[1].value
    assert {"KPI", "default", "selected", "change %"} <= set(kpi.columns)
    row = kpi.set_index("KPI").loc["HVAC energy, all carriers (kWh)"]
    assert row["change %"] == "-20.0 %"
    assert kpi.set_index("KPI").loc["  of which district heating (kWh)", "change %"] == "n/a"  # 0 in both runs
    texts = [str(c.proto.spec) for c in at.get("plotly_chart")]
    assert any("totals: default 100.00 kWh, selected 80.00 kWh" in t for t in texts), "building energy over time"
    assert not any("nan" in str(v).lower() for v in kpi.to_numpy().ravel())


@pytest.mark.slow
def test_validation_launch_runs_energyplus_in_the_background(env):
    at = _app()
    at.switch_page("pages/logs.py").run()
    at.file_uploader(key="log_upload").set_value(("one.csv", _subset_csv(("Core_bottom",), days=3), "text/csv")).run()
    at.button[0].click().run()
    at.switch_page("pages/validation.py").run()
    _clean(at, "validation form")
    at.number_input[0].set_value(2)  # days: 1-2 January 2017 (the Monday has the air loops on)
    [b for b in at.button if b.label == "Launch the validation"][0].click().run()
    assert at.session_state["bsel_validation_job"]
    deadline = time.time() + 240
    fractions = []
    while time.time() < deadline:
        at.run()
        _no_crash(at, "validation running")
        bars = at.get("progress")
        fractions += [b.value for b in bars]
        if any("Validation finished" in m.value for m in [*at.info, *at.success, *at.warning]) or at.error:
            break
        time.sleep(0.5)
    _clean(at, "validation finished")
    assert fractions, "no progress bar was shown while the validation ran"
    assert fractions == sorted(fractions)
    assert any("starts on a Sunday" in w.value for w in at.warning)  # 1 January 2017: the loops are off
    # the guard ran (on by default) and says what Export ships
    assert any("Guarded assignment" in m.value and "Export ships" in m.value for m in [*at.success, *at.warning])
    frames = [d.value for d in at.dataframe]
    history = [f for f in frames if "simulations" in f.columns]
    assert history and history[0]["default and selected"].iloc[0] == 2  # run history, newest first
    assert history[0]["guard"].iloc[0].isdigit()  # the job's report counts the guard's runs too
    kpi = next(f for f in frames if "KPI" in f.columns)
    assert {"HVAC energy, all carriers (kWh)", "Discomfort, mean per zone (K*h)"} <= set(kpi["KPI"])


@pytest.mark.slow
def test_finetune_launch_trains_in_the_background(env):
    """Fine-tune one one-day episode next to per-zone agents from scratch: the curves, the flat lines, the guard's
    verdict on the fine-tuned policies, all from a real worker process (EnergyPlus, PPO)."""
    at = _app()
    at.switch_page("pages/finetune.py").run()
    _clean(at, "fine-tune form")
    at.date_input[0].set_value(dt.date(2017, 1, 3))  # a Tuesday: the air loops run
    at.number_input[0].set_value(1)  # days per episode
    at.number_input[1].set_value(1)  # episodes
    [b for b in at.button if b.label == "Launch the fine-tuning"][0].click().run()
    assert at.session_state["bsel_finetune_job"]
    deadline = time.time() + 400
    fractions = []
    while time.time() < deadline:
        at.run()
        _no_crash(at, "fine-tuning running")
        fractions += [b.value for b in at.get("progress")]
        if at.get("plotly_chart") or at.error:
            break
        time.sleep(1.0)
    _clean(at, "fine-tuning finished")
    assert fractions and fractions == sorted(fractions)
    summary = next(d.value for d in at.dataframe if "Method" in d.value.columns)
    assert list(summary["Method"]) == ["Selected policies, fine-tuned", "Per-zone agents from scratch"]
    assert (summary["Episodes"] == 1).all()
    assert "Fine-tuned policies against the building's controller" in _texts(at)
    assert any("improvement by the rule above" in m.value for m in [*at.success, *at.warning])
    text = _texts(at)
    assert "nan" not in text.lower().split()


def _fake_task(params, progress):  # run by the worker process in test_job_runner
    for i in range(params["steps"]):
        progress("default", i + 1, params["steps"])
        time.sleep(params.get("sleep", 0.01))
    if params.get("fail"):
        raise RuntimeError("simulated failure")
    return {"answer": 42}


def test_job_runner_reports_progress_and_result(tmp_path):
    ok = start_job(tmp_path, "tests.app.test_pages:_fake_task", {"steps": 5})
    bad = start_job(tmp_path, "tests.app.test_pages:_fake_task", {"steps": 2, "fail": True})
    deadline = time.time() + 60
    while time.time() < deadline and not (read_job(tmp_path, ok).finished and read_job(tmp_path, bad).finished):
        time.sleep(0.1)
    done, failed = read_job(tmp_path, ok), read_job(tmp_path, bad)
    assert done.state == "done" and done.result == {"answer": 42} and done.fraction == 1.0
    assert failed.state == "failed" and "simulated failure" in failed.error
    assert {j.job_id for j in list_jobs(tmp_path)} == {ok, bad}
    with pytest.raises(ValueError, match="unknown task"):
        start_job(tmp_path, "nope", {})


def test_job_can_be_stopped(tmp_path):
    job = start_job(tmp_path, "tests.app.test_pages:_fake_task", {"steps": 1000, "sleep": 0.05})
    deadline = time.time() + 60
    while read_job(tmp_path, job).done < 1 and time.time() < deadline:  # wait until the task runs
        time.sleep(0.1)
    assert cancel_job(tmp_path, job)
    while not read_job(tmp_path, job).finished and time.time() < deadline:
        time.sleep(0.1)
    status = read_job(tmp_path, job)
    assert status.state == "failed" and "signal" in status.error


def test_phase_progress_is_monotone():
    seen = []
    cb = PhaseProgress(lambda done, total, msg: seen.append(done / total), n_phases=2)
    for phase in ("default", "selected"):
        for k in range(0, 11):
            cb(phase, k, 10)
    assert seen == sorted(seen) and seen[0] == 0 and seen[-1] == 1


# ---------------------------------------------------------------------------------------------------- helpers


def test_page_guard_turns_exceptions_into_errors():
    def page():
        from bsel.app.frame import page_guard

        with page_guard("Test"):
            raise RuntimeError("the model has no zones")

    at = AppTest.from_function(page).run()
    assert not at.exception
    assert "the model has no zones" in at.error[0].value
    assert "unexpected RuntimeError" in at.error[0].value  # not a bsel error: said so, with no traceback
    assert not at.expander and "Traceback" not in at.error[0].value
    crash = at.session_state.get(K_PAGE_ERROR)
    assert crash["page"] == "Test" and crash["type"] == "RuntimeError" and "no zones" in crash["message"]
    with pytest.raises(AssertionError, match="the Test page failed"):
        _no_crash(at, "a failing page")


def test_page_guard_clears_the_record_of_an_earlier_run():
    def page():
        import streamlit as st

        from bsel.app.frame import page_guard

        with page_guard("Flaky"):
            if st.session_state.setdefault("runs", 0) == 0:
                st.session_state["runs"] = 1
                raise RuntimeError("first run fails")
            st.write("second run works")

    at = AppTest.from_function(page).run()
    assert at.session_state.get(K_PAGE_ERROR)["message"] == "first run fails"
    at.run()
    _clean(at, "second run")


@pytest.mark.parametrize(
    ("name", "data", "match"),
    [
        ("x.exe", b"MZ", "expected a .csv"),
        ("empty.csv", b"", "empty"),
        ("big.csv", b"x" * 2048, "more than"),
    ],
)
def test_save_upload_refuses(tmp_path, name, data, match):
    with pytest.raises(UploadError, match=match):
        save_upload(name, data, tmp_path, allowed=("csv",), max_bytes=1024)


def test_save_upload_sanitises_names(tmp_path):
    path = save_upload("../../etc/pass wd.csv", b"a,b\n", tmp_path, allowed=("csv",), max_bytes=1024)
    assert path.parent == tmp_path and path.name.endswith("_pass_wd.csv")
    assert safe_name("..\\..\\x.csv") == "x.csv"


def test_check_log_uploads_keeps_nothing_on_error(tmp_path):
    good = _subset_csv(("Core_bottom",), days=1)
    sources, issues = check_log_uploads([("a.csv", good), ("b.csv", good)], tmp_path, max_bytes=10**8, zones=ZONES)
    assert not sources and issues  # the same steps twice: duplicated rows, located in both files
    assert issues[0].file == "b.csv" and issues[0].row == 2 and "a.csv, line 2" in issues[0].message
    assert not any(tmp_path.iterdir())
    sources, issues = check_log_uploads([("a.csv", good)], tmp_path, max_bytes=10**8, zones=ZONES)
    assert not issues and Path(sources[0].path).read_bytes() == good


def test_the_validation_page_offers_an_anchor_only_when_the_fixed_fraction_beats_the_shipped_assignment():
    from bsel.validation.baseline import anchor_offer

    default = {"total_kwh": 5273.6, "objective_energy": 5273.6}
    best = {"fraction": 0.3, "total_kwh": 3987.0, "objective_energy": 3987.0}
    worse = {"total_kwh": 4298.0, "objective_energy": 4298.0}
    fraction, text = anchor_offer({"default": default, "selected": worse, "best fixed fraction": best})
    assert fraction == 0.3 and "3987.0 kWh of objective energy" in text and "selected assignment's 4298.0" in text
    # the guarded assignment is what would ship: it is the one compared
    better = {"total_kwh": 3342.6, "objective_energy": 3342.6}
    assert anchor_offer({"default": default, "selected": worse, "guarded": better, "best fixed fraction": best}) is None
    assert anchor_offer({"default": default, "selected": worse}) is None
    # without the objective's energy on both sides, HVAC energy is compared
    offer = anchor_offer({"selected": {"total_kwh": 4298.0}, "best fixed fraction": best})
    assert offer is not None and "of HVAC energy" in offer[1]


# ------------------------------------------------------------------------------------- one story across pages


def _frame(at: AppTest, column: str) -> pd.DataFrame:
    """The page's table that has ``column``."""
    found = [d.value for d in at.dataframe if column in d.value.columns]
    assert found, f"no table with a column {column!r} on the page"
    return found[0]


def _all_text(at: AppTest) -> str:
    parts = [e.value for kind in (at.markdown, at.caption, at.info, at.success, at.warning, at.error) for e in kind]
    return "\n".join(str(p) for p in parts)


def _guarded_report(picks: dict[str, str], group: str) -> dict:
    """A validation report as the Validation job leaves it (``bsel-validation/1``): the first zone keeps its pick,
    the second a constant fraction found by the refinement, the third is handed back by the guard; the guard notes
    a minimum below the library's range for the first and the third."""
    z0, z1, z2 = list(picks)[:3]
    note = "its own minimum fraction 0.094 lies below the library's range (0.1); no policy can reproduce it"
    kpis = {"total_kwh": 70.0, "discomfort_kh": 1.0, "objective_energy": 70.0}
    return {
        "format": "bsel-validation/1",
        "building": "B_Denver",
        "start": "01-01",
        "days": 1,
        "group_id": group,
        "assignment": dict(picks),
        "default": {"total_kwh": 100.0, "discomfort_kh": 1.0, "objective_energy": 100.0},
        "selected": {"total_kwh": 80.0, "discomfort_kh": 1.0, "objective_energy": 80.0},
        "verdict": {"improvement": True, "reason": "saves 20.0 % of total_kwh with discomfort within tolerance"},
        "refined": {"assignment": {z0: picks[z0], z1: "fixed:0.35", z2: picks[z2]}, "kpis": kpis, "runs": 1},
        "guarded": {
            "assignment": {z0: picks[z0], z1: "fixed:0.35", z2: None},
            "kpis": kpis,
            "verdict": {"improvement": True, "summary": "improvement: saves 30.0 % of total_kwh"},
            "reverted": {
                z2: "handing it back to the default controller saves 1.2 kWh-equivalent of energy and comfort "
                "together (what it runs does not help)"
            },
            "notes": {z0: note, z2: note},
            "choice": "kept zones",
            "runs": 3,
        },
        "floors": {z0: 0.3, z1: 0.3, z2: None},
    }


def _store_guarded_validation(store_path: Path, report: dict, shipped_run: bool = False) -> None:
    """The stored runs of ``report``'s validation: default, selected, and the refinement's run of the assignment
    the guard ships (its zone results differ from both); with ``shipped_run``, also the run of that assignment
    with its time series that the validation workflow stores (controller ``guarded``)."""
    from bsel.store import ResultsStore

    store = ResultsStore(store_path)
    group = report["group_id"]
    zones = list(report["assignment"])
    config = {"start": report["start"], "days": report["days"], "assignment": report["assignment"]}
    shipped = {**config, "assignment": report["guarded"]["assignment"]}
    runs = [
        ("validation", "default", config, 1.0),
        ("validation", "selected", config, 0.8),
        ("refinement", "candidate", shipped, 0.7),
    ]
    if shipped_run:
        runs.append(("validation", "guarded", shipped, 0.7))
    for kind, controller, cfg, scale in runs:
        run = store.start_run(kind, "B_Denver", controller, cfg, group_id=group)
        kpis = {"total_kwh": 100 * scale, "discomfort_kh": 1.0, "reheat_kwh": 50 * scale, "floor_area_m2": 1000.0}
        frame = pd.DataFrame({"zone": zones, "hvac_kwh": [100 * scale / len(zones)] * len(zones)})
        series = None
        if kind == "validation":
            ts = pd.date_range("2017-01-01", periods=8, freq="15min")
            series = pd.DataFrame(
                {
                    "timestamp": np.tile(ts, len(zones)),
                    "zone": np.repeat(zones, len(ts)),
                    "action": 0.3 * scale,
                    "zone_temp_c": 21.0,
                    "reheat_kwh": 0.1 * scale,
                    "cooling_kwh": 0.0,
                    "fan_kwh": 0.01,
                    "hvac_kwh": 100 * scale / (len(zones) * len(ts)),
                }
            )
        store.finish_run(run, kpis, frame, series)


def test_validation_page_separates_handed_back_zones_from_notes_and_charts_what_ships(env):
    """A guarded validation: the handed-back zone and the notes are two tables, the charts show the shipped
    (guarded) assignment beside the pick and the default, the history counts every simulation (2 validation runs,
    1 refinement run, 3 guard runs) under a name saying building, period and assignment, a one-day period carries
    the advice to validate over a month, and no saving is written as a signed kWh figure."""
    import json
    import re

    from bsel.app.loaders import validation_detail, validation_groups, validation_runs
    from bsel.app.state import K_LAST_VALIDATION

    picks = {z: f"tiny/{i}" for i, z in enumerate(ZONES[:3])}
    report = _guarded_report(picks, "val-guarded")
    _store_guarded_validation(env / "results" / "bsel.duckdb", report)
    for cached in (validation_groups, validation_runs, validation_detail):  # the pages cache the store for 3 s
        cached.clear()
    at = _app()
    at.session_state[K_LAST_VALIDATION] = report
    at.session_state["bsel_validation_group"] = "val-guarded"
    at.switch_page("pages/validation.py").run()
    _clean(at, "validation with a guarded report")
    back = _frame(at, "why it goes back")
    assert list(back["zone"]) == [ZONES[2]]
    assert "saves 1.2 kWh-equivalent" in back["why it goes back"].iloc[0] and "0.094" in back["note"].iloc[0]
    notes = _frame(at, "keeps")
    assert list(notes["zone"]) == [ZONES[0]]  # keeps its policy: a note, not a hand-back
    assert notes["policy id"].iloc[0] == picks[ZONES[0]] and "trained for" in notes["keeps"].iloc[0]
    history = _frame(at, "simulations").set_index("id")
    row = history.loc["val-guarded"]
    assert row["simulations"] == "6" and row["refinement"] == 1 and row["guard"] == "3"
    assert row["validation"].startswith("B_Denver, 01-01 + 1 d: ships 1 of 3 zones with a policy, 1 with a constant")
    specs = {c.proto.id: c.proto.spec for c in at.get("plotly_chart")}
    zone_chart = next(s for k, s in specs.items() if "validation_zone_chart" in k)
    zone_chart = json.loads(zone_chart)
    assert {t["name"] for t in zone_chart["data"]} == {"default", "selected", "guarded"}
    assert zone_chart["layout"]["yaxis"]["tickformat"] == ",.3~f"  # kWh in plain numbers, no SI prefix
    text = _all_text(at)
    assert "too few to trust the verdict" in text and "Validate over a month" in text
    assert "What ships (the guarded assignment): improvement: saves 30.0 % of HVAC energy" in text
    assert "total_kwh" not in text
    assert not re.search(r"\+\s?\d[\d,.]*\s?kWh", text), "a saving written as a signed kWh figure"


def test_validation_page_charts_the_stored_run_of_what_ships_over_time(env):
    """A validation whose guard ships a refined assignment, with the run of that assignment stored with its time
    series (as :func:`bsel.workflows.validate.validate_selection` stores it): the per-zone and time-series charts
    show it as "guarded" beside the pick and the default, the energy chart over time adds up to the table's
    guarded total, and the history counts the run."""
    import json

    from bsel.app.loaders import validation_detail, validation_groups, validation_runs
    from bsel.app.state import K_LAST_VALIDATION

    picks = {z: f"tiny_r0/{i}" for i, z in enumerate(ZONES[:3])}
    report = _guarded_report(picks, "val-shipped-run")
    _store_guarded_validation(env / "results" / "bsel.duckdb", report, shipped_run=True)
    for cached in (validation_groups, validation_runs, validation_detail):  # the pages cache the store for 3 s
        cached.clear()
    at = _app()
    at.session_state[K_LAST_VALIDATION] = report
    at.session_state["bsel_validation_group"] = "val-shipped-run"
    at.switch_page("pages/validation.py").run()
    _clean(at, "validation with the run of what ships")
    specs = {c.proto.id: json.loads(c.proto.spec) for c in at.get("plotly_chart")}
    zone_chart = next(s for k, s in specs.items() if "validation_zone_chart" in k)
    assert {t["name"] for t in zone_chart["data"]} == {"default", "selected", "guarded"}
    over_time = [s for s in specs.values() if s["layout"]["title"]["text"].startswith("Building HVAC energy per")]
    assert over_time, "no chart of the building's energy over time"
    assert {t["name"] for t in over_time[0]["data"]} == {"default", "selected", "guarded"}
    assert "guarded 70.00 kWh" in over_time[0]["layout"]["title"]["text"]  # the stored run's total
    temperature = [s for s in specs.values() if "zone temperature" in s["layout"]["title"]["text"]]
    assert {t["name"] for t in temperature[0]["data"]} == {"default", "selected", "guarded"}
    assert not any("is not on these charts" in c.value for c in at.caption)
    row = _frame(at, "simulations").set_index("id").loc["val-shipped-run"]
    assert row["simulations"] == "7" and row["run of what ships"] == 1 and row["default and selected"] == 2


def _spy_media(monkeypatch) -> list[bytes]:
    """The bytes every download button of the run hands out (Streamlit's in-memory media store, observed)."""
    from streamlit.runtime.memory_media_file_storage import MemoryMediaFileStorage

    seen: list[bytes] = []
    real = MemoryMediaFileStorage.load_and_get_id

    def spy(self, path_or_data, mimetype, kind, filename=None):
        if isinstance(path_or_data, bytes):
            seen.append(path_or_data)
        return real(self, path_or_data, mimetype, kind, filename)

    monkeypatch.setattr(MemoryMediaFileStorage, "load_and_get_id", spy)
    return seen


def test_export_table_is_what_the_zip_holds(env, monkeypatch):
    """The Export page with a guarded validation report of its selection: its table rows are the zip's manifest
    (the zones kept, with policy or constant fraction and floor; the handed-back zone marked as going back to the
    building's controller and listed there as such), and the message counts the same zones."""
    import io
    import json
    import zipfile

    from bsel.app.export_view import HANDED_BACK
    from bsel.app.state import K_LAST_VALIDATION

    zones = ZONES[:3]
    at = _app()
    at.switch_page("pages/logs.py").run()
    at.file_uploader(key="log_upload").set_value(("three.csv", _subset_csv(zones, days=3), "text/csv")).run()
    at.button[0].click().run()
    at.switch_page("pages/export.py").run()
    _clean(at, "export before validation")
    picks = dict(zip(*(_frame(at, "in the zip")[c] for c in ("zone", "selected policy id")), strict=True))
    assert sorted(picks) == sorted(zones)
    at.session_state[K_LAST_VALIDATION] = _guarded_report({z: picks[z] for z in zones}, "val-export")
    at.run()
    _clean(at, "export with the report")
    table = _frame(at, "in the zip").set_index("zone")
    assert table.loc[zones[2], "in the zip"] == HANDED_BACK
    assert table.loc[zones[1], "constant fraction"] == "0.35" and table.loc[zones[0], "ventilation floor"] == "0.30"
    assert any("The zip holds 2 of the 3 zone(s)" in s.value for s in at.success)
    seen = _spy_media(monkeypatch)
    [b for b in at.button if b.label == "Build the zip"][0].click().run()
    _clean(at, "export zip")
    assert seen, "no zip handed out"
    with zipfile.ZipFile(io.BytesIO(seen[-1])) as z:
        manifest = json.loads(z.read("manifest.json"))
        onnx_files = sorted(n for n in z.namelist() if n.endswith(".onnx"))
    shipped = table[table["in the zip"] != HANDED_BACK]
    assert sorted(manifest["zones"]) == sorted(shipped.index)
    assert len(onnx_files) == len(shipped)
    for zone, row in shipped.iterrows():
        entry = manifest["zones"][zone]
        assert entry["policy_id"] == row["policy id"]
        assert (entry.get("fixed_fraction") is None) == (row["constant fraction"] == "")
        assert f"{entry['floor']:.2f}" == row["ventilation floor"]
    back = sorted(table.index[table["in the zip"] == HANDED_BACK])
    assert manifest["validation"]["default_controller_zones"] == back


def _finetune_result(transfer_cost: float, guard_improves: bool) -> dict:
    """A fine-tuning job's result (:func:`bsel.app.tasks.run_finetune`'s keys) after one training episode."""
    rows = []
    for method, cost in (("transfer", transfer_cost), ("marl", 130.0)):
        rows.append(
            {
                "method": method,
                "seeds": 1,
                "episodes": 1,
                "episode_0": 120.0,
                "first_mean": cost,
                "last_mean": (120.0 + cost) / 2,  # episodes 0 and 1: the last-5 window holds both
                "last_energy": 100.0,
                "last_discomfort_kh": 1.0,
                "vs_default": (120.0 + cost) / 2 / 125.0 - 1,
                "vs_best_fixed": (120.0 + cost) / 2 / 110.0 - 1,
            }
        )
    verdict = {"improvement": guard_improves, "summary": "improvement: saves 4.0 % of total_kwh"}
    return {
        "summary": rows,
        "mean_curves": [{"episode": 0, "transfer": 120.0, "marl": 120.0}, {"episode": 1, "transfer": transfer_cost}],
        "default": 125.0,
        "best_fixed": 110.0,
        "best_fraction": 0.3,
        "validation": {"format": "bsel-validation/1", "guarded": {"verdict": verdict}},
    }


def test_finetune_verdict_follows_the_rule_the_page_states():
    """Below the building's controller is not enough: the result must lie below the best fixed fraction too (and
    the guard must agree); the windows' labels say how many episodes they hold; episode ticks are whole."""
    from bsel.app.retraining import finetune_verdict, retraining_figure, summary_frame

    below_default_only = _finetune_result(transfer_cost=110.0, guard_improves=True)  # last mean 115
    ok, why = finetune_verdict(below_default_only)
    assert not ok and "not below the best fixed fraction's 110.0 (0.3 in every zone)" in why
    ok, why = finetune_verdict(_finetune_result(transfer_cost=90.0, guard_improves=True))  # last mean 105
    assert ok and "below the building's controller and the best fixed fraction" in why
    ok, why = finetune_verdict(_finetune_result(transfer_cost=90.0, guard_improves=False))
    assert not ok and "the guard's check" in why
    columns = list(summary_frame(below_default_only).columns)
    assert "Episode 1 (kWh-eq.)" in columns and "Episodes 0-1 (mean, before training included) (kWh-eq.)" in columns
    assert not any("First 10" in c or "Last 5" in c for c in columns)
    axis = retraining_figure(below_default_only).layout.xaxis
    assert axis.tickformat == "d" and axis.dtick == 1


def test_finetune_page_asks_before_exporting_a_result_that_fails_its_rule(env):
    from bsel.app.jobs import write_json_atomic

    jobs = env / "results" / "jobs" / "ft-test"
    jobs.mkdir(parents=True, exist_ok=True)
    write_json_atomic(jobs / "job.json", {"task": "finetune", "params": {}, "created": time.time()})
    result = {**_finetune_result(transfer_cost=110.0, guard_improves=True), "transfer_folder": str(env / "nowhere")}
    write_json_atomic(jobs / "progress.json", {"state": "done", "result": result, "updated": time.time()})
    at = _app()
    at.session_state["bsel_finetune_job"] = "ft-test"
    at.switch_page("pages/finetune.py").run()
    _clean(at, "fine-tune result below the default only")
    assert any("Not an improvement by the rule above" in w.value for w in at.warning)
    assert not any("An improvement" in m.value for m in at.success)
    assert [c for c in at.checkbox if c.key == "finetune_export_anyway"], "no explicit 'export anyway'"
    assert not at.get("download_button")


def test_log_errors_point_to_the_pages_own_help(env):
    """An unexpected column's message sends the engineer to the Logs page's own help, never to a docs/ file."""
    from bsel.app.ui import error_message
    from bsel.errors import InputError

    text = _subset_csv(("Core_bottom",), days=1).decode().splitlines()
    text = [f"{line},{'x_extra' if i == 0 else '1'}" for i, line in enumerate(text)]
    text[0] = text[0].replace("x_extra", "ventilation_note")
    at = _app()
    at.switch_page("pages/logs.py").run()
    at.file_uploader(key="log_upload").set_value(("extra.csv", "\n".join(text).encode(), "text/csv")).run()
    at.button[0].click().run()
    _no_crash(at, "refused upload")
    issues = _frame(at, "message")
    shown = " ".join([*issues["message"], *(e.value for e in at.error)])
    assert "ventilation_note" in shown and "'Log format: the columns' help on the Logs page" in shown
    assert "docs/" not in shown and ".md" not in shown
    assert "docs/" not in error_message(InputError("see docs/LOG_FORMAT.md for the expected columns"))


def test_the_shipped_assignment_is_found_among_the_stored_runs():
    """The run charted as "guarded" is the one whose assignment the guard ships: the selected run when the guard
    kept the pick, the default run when it handed every zone back, a refinement run for a refined assignment;
    without the guard nothing is called guarded (the pick ships)."""
    import json

    from bsel.app.validation_view import label_runs

    pick = {"A": "p1", "B": "p2"}
    runs = pd.DataFrame(
        [
            ("r-default", "default", "done", {"assignment": pick}),
            ("r-selected", "selected", "done", {"assignment": pick}),
            ("r-refined", "candidate", "done", {"assignment": {"A": "fixed:0.30", "B": None}}),
            ("r-failed", "candidate", "failed", {"assignment": {"A": None, "B": "p2"}}),
        ],
        columns=["run_id", "controller", "status", "config"],
    ).assign(config_json=lambda f: f["config"].map(json.dumps))

    def guarded(assignment):
        return {"assignment": pick, "guarded": {"assignment": assignment}}

    assert label_runs(runs, guarded(dict(pick)))["r-selected"] == ["selected", "guarded"]
    assert label_runs(runs, guarded({"A": None, "B": None}))["r-default"] == ["default", "guarded"]
    names = label_runs(runs, guarded({"A": "fixed:0.30", "B": None}))
    assert names["r-refined"] == ["guarded"] and names["r-selected"] == ["selected"]
    assert label_runs(runs, guarded({"A": None, "B": "p2"})).keys() == {"r-default", "r-selected"}  # not stored
    assert "guarded" not in sum(label_runs(runs, {"assignment": pick}).values(), [])
    # the run the validation stored for what ships (with its time series) is the one charted, report or not
    shipped = pd.DataFrame(
        [("r-shipped", "guarded", "done", json.dumps({"assignment": {"A": "fixed:0.30", "B": None}}))],
        columns=["run_id", "controller", "status", "config_json"],
    )
    with_run = pd.concat([runs, shipped], ignore_index=True)
    names = label_runs(with_run, guarded({"A": "fixed:0.30", "B": None}))
    assert names["r-shipped"] == ["guarded"] and "r-refined" not in names
    assert label_runs(with_run, None)["r-shipped"] == ["guarded"]


def test_the_history_counts_what_it_knows_and_says_what_it_does_not():
    from bsel.app.validation_view import history_table

    groups = pd.DataFrame(
        [
            {
                "group_id": "val-0669ce2da512",
                "created_at": pd.Timestamp("2026-01-05 10:00"),
                "building": "B_SF",
                "status": "done",
                "n_runs": 2,
                "n_refinement": 40,
                "start": "01-15",
                "days": 1,
                "rotate": False,
                "label": None,
            }
        ]
    )
    row = history_table(groups, {}).iloc[0]
    assert row["validation"] == "B_SF, 01-15 + 1 d: selected assignment" and row["id"] == "val-0669ce2da512"
    assert row["simulations"] == "42 stored (guard and reference: no report)" and row["guard"].startswith("not known")
    report = {"assignment": {"A": "p", "B": "q"}, "guarded": {"assignment": {"A": "p", "B": None}, "runs": 2}}
    report["baseline"] = {"fixed": [{"fraction": f / 10} for f in range(1, 11)]}
    row = history_table(groups, {"val-0669ce2da512": report}).iloc[0]
    assert row["simulations"] == str(2 + 40 + 2 + 11)  # default + selected, refinement, guard, reference
    assert row["validation"] == "B_SF, 01-15 + 1 d: ships 1 of 2 zones with a policy"


# ------------------------------------------------------------------------------------------- plain words


def _shown(at: AppTest) -> str:
    """Everything a page shows an engineer, collapsed parts included: its texts, the column names and cells of
    its tables, its metrics and its charts (the figure's JSON: titles, axis titles, trace names, hover data)."""
    kinds = (at.title, at.header, at.subheader, at.markdown, at.caption, at.info, at.success, at.warning, at.error)
    parts = [str(e.value) for kind in kinds for e in kind]
    parts += [f"{m.label} {m.value}" for m in at.metric]
    for table in at.dataframe:
        frame = table.value
        parts.append(" | ".join(map(str, [*frame.index.names, *frame.columns])))
        parts += [str(v) for v in frame.reset_index().to_numpy().ravel()]
    parts += [str(c.proto.spec) for c in at.get("plotly_chart")]
    return "\n".join(parts)


def _no_jargon_or_bare_ids(at: AppTest, where: str, labels: dict[str, str]) -> None:
    """No term of :data:`bsel.app.labels.JARGON` without its plain words, and no policy id of ``labels`` (policy
    id -> plain label) without its label, anywhere on the page."""
    import re

    from bsel.app.labels import unlabelled_jargon

    text = _shown(at)
    assert not unlabelled_jargon(text), f"{where}: {unlabelled_jargon(text)} without their plain words"
    ids = re.findall(r"(?<![\w/])tiny_r\d+/\d+(?![\w/])", text)
    bare = sorted({i for i in ids if labels[i] not in text})
    assert not bare, f"{where}: policy ids without their plain label: {bare[:5]}"


def test_jargon_is_shown_only_with_its_plain_words():
    from bsel.app.labels import JARGON, unlabelled_jargon

    assert unlabelled_jargon("ESS: effective sample size of the importance weights") == ["importance weights"]
    assert unlabelled_jargon("12 (zone, method) pairs score every policy the same") == ["(zone, method) pairs"]
    assert unlabelled_jargon("trained for zone | variant | diversity_weight") == ["diversity_weight"]
    assert unlabelled_jargon(f"y: {JARGON['K-Means inertia']} (K-Means inertia)") == []
    assert unlabelled_jargon("diversity weight 1, seed 0") == []


@pytest.mark.slow
def test_no_page_shows_jargon_or_a_bare_policy_id(env):
    """Every page on the sample data, its collapsed help and full tables included: the method's terms only with
    their plain words (:data:`bsel.app.labels.JARGON`), every policy id next to its plain label."""
    from bsel.app.labels import policy_labels
    from bsel.policies import PolicyLibrary

    labels = policy_labels(PolicyLibrary.load(env / "library").manifest)
    at = _app()
    for page in PAGES:
        at.switch_page(f"pages/{page}.py").run()
        _clean(at, page)
        _no_jargon_or_bare_ids(at, page, labels)


# ----------------------------------------------------------------------------------- a model by path


@pytest.mark.slow
def test_a_model_of_ones_own_with_generated_logs_reaches_rankings_and_selection(env, tmp_path):
    """An EnergyPlus model bsel does not bundle (the ASHRAE 90.1-2019 large office that ships with
    pyenergyplus, 15 VAV zones on 3 air loops), loaded by path through the Building page's upload, with one day
    of its own logs generated in EnergyPlus (the default controller with exploration), uploaded on the Logs page:
    Rankings and Selection work on its zones without an error, the method's terms only with their plain words and
    every policy id next to its plain label."""
    from bsel.app.labels import policy_labels
    from bsel.buildings import get_building
    from bsel.buildings.registry import pyenergyplus_data_dir
    from bsel.logs.generate import GenerateConfig, generate_logs
    from bsel.policies import PolicyLibrary

    data = pyenergyplus_data_dir()
    model = data / "model" / "ASHRAE901_OfficeLarge_STD2019_Denver.idf"
    weather = data / "weather" / "USA_CO_Denver-Aurora-Buckley.AFB.724695_TMY3.epw"
    spec = get_building(str(model), weather)
    zones = sorted(spec.load().zone_names)
    logs = tmp_path / "large_office.csv"
    generate_logs(spec, GenerateConfig(start="01-03", days=1, explore_band=0.1, seed=0), logs)
    labels = policy_labels(PolicyLibrary.load(env / "library").manifest)

    at = _app()
    at.switch_page("pages/building.py").run()
    at.radio(key="building_mode").set_value("Upload a model").run()
    at.file_uploader(key="model_upload").set_value((model.name, model.read_bytes(), "text/plain"))
    at.file_uploader(key="weather_upload").set_value((weather.name, weather.read_bytes(), "text/plain"))
    at.run()
    [b for b in at.button if b.label == "Use this building"][0].click().run()
    _clean(at, "the large office by path")
    assert at.metric[0].value == "15" and at.metric[1].value == "3"
    at.switch_page("pages/logs.py").run()
    at.file_uploader(key="log_upload").set_value((logs.name, logs.read_bytes(), "text/csv")).run()
    at.button[0].click().run()
    _clean(at, "its generated logs")
    assert any("Using 1 uploaded file(s)" in m.value for m in at.success)

    at.switch_page("pages/rankings.py").run()
    _clean(at, "rankings of the large office")
    _no_jargon_or_bare_ids(at, "rankings of the large office", labels)
    assert at.selectbox(key="rankings_zone").options == zones
    at.switch_page("pages/selection.py").run()
    _clean(at, "selection of the large office")
    _no_jargon_or_bare_ids(at, "selection of the large office", labels)
    assignment = _frame(at, "policy_id")
    assert sorted(assignment["zone"]) == zones and assignment["policy_id"].isin(list(labels)).all()
    assert any(f"Assignment: {len(zones)} zones" in h.value for h in at.subheader)
