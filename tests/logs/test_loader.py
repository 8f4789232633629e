"""Tests of the log loader and validator (bsel.logs.loader): valid logs, one test per error kind, figures."""

from __future__ import annotations

import io
import json
import pickle
import time
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bsel.logs import (
    ALL_COLUMNS,
    REQUIRED_COLUMNS,
    STATE_NAMES,
    LogIssue,
    LogTable,
    LogValidationError,
    UnknownZoneError,
    check_logs,
    format_table_markdown,
    load_logs,
    to_arrays,
)

ZONES = ("Core_ZN", "Perimeter_ZN_1")
DOC = Path(__file__).resolve().parents[2] / "docs" / "LOG_FORMAT.md"


def make_frame(zones=ZONES, days: int = 1, start: str = "2017-01-01", seed: int = 0) -> pd.DataFrame:
    """A valid log as a DataFrame of text-ready values: ``days`` of 15-minute steps per zone, zone by zone."""
    rng = np.random.default_rng(seed)
    ts = pd.date_range(start, periods=96 * days, freq="15min")
    n = len(ts)
    parts = []
    for k, zone in enumerate(zones):
        on = ((ts.hour >= 6) & (ts.hour < 20)).astype(int)
        parts.append(
            pd.DataFrame(
                {
                    "timestamp": ts.strftime("%Y-%m-%d %H:%M"),
                    "zone": zone,
                    "outdoor_temp_c": rng.normal(5.0, 3.0, n).round(2),
                    "direct_solar_w_m2": rng.uniform(0.0, 500.0, n).round(1),
                    "hour": ts.hour,
                    "zone_rh_pct": rng.uniform(20.0, 60.0, n).round(1),
                    "zone_temp_c": rng.normal(21.0, 1.0, n).round(2),
                    "occupied": on,
                    "action": np.where(on == 1, 0.3 + 0.1 * (k % 5), 0.0),
                    "reheat_kwh": np.where(on == 1, rng.uniform(0.0, 1.0, n), 0.0).round(3),
                    "cooling_kwh": np.where(on == 1, rng.uniform(0.0, 1.0, n), 0.0).round(3),
                    "hvac_on": on,
                }
            )
        )
    return pd.concat(parts, ignore_index=True)


def to_bytes(frame: pd.DataFrame) -> bytes:
    return frame.to_csv(index=False, lineterminator="\n").encode("utf-8")


def set_cell(row: int, col: str, value) -> Callable[[pd.DataFrame], bytes]:
    """Mutation: data row ``row`` (0-based, so CSV line ``row + 2``) of ``col`` becomes ``value``."""

    def mutate(df: pd.DataFrame) -> bytes:
        df = df.astype({col: object})
        df.loc[row, col] = value
        return to_bytes(df)

    return mutate


def edit_lines(edit: Callable[[list[str]], list[str]]) -> Callable[[pd.DataFrame], bytes]:
    def mutate(df: pd.DataFrame) -> bytes:
        return "\n".join(edit(to_bytes(df).decode().splitlines())).encode("utf-8")

    return mutate


def replace_text(old: str, new: str) -> Callable[[pd.DataFrame], bytes]:
    return lambda df: to_bytes(df).decode().replace(old, new).encode("utf-8")


def _zip(df: pd.DataFrame) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("logs.csv", to_bytes(df))
    return buf.getvalue()


def _drop_row(row: int) -> Callable[[pd.DataFrame], bytes]:
    return lambda df: to_bytes(df.drop(index=row))


UNPICKLED: list[str] = []


def _record_unpickling(tag: str) -> str:
    UNPICKLED.append(tag)
    return tag


class Trap:
    """Unpickling this calls :func:`_record_unpickling`: a loader that unpickled anything would be caught."""

    def __reduce__(self):
        return (_record_unpickling, ("unpickled",))


# --------------------------------------------------------------------------------------------------------------
# Valid logs
# --------------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def frame() -> pd.DataFrame:
    return make_frame()


@pytest.fixture(scope="module")
def table(frame) -> LogTable:
    return load_logs(to_bytes(frame), name="sample.csv", zones=ZONES)


def test_valid_log_loads_typed_and_sorted(frame):
    shuffled = frame.sample(frac=1.0, random_state=1)  # rows in any order are fine
    t = load_logs(to_bytes(shuffled), name="sample.csv", zones=ZONES)
    f = t.frame
    assert list(f.columns) == list(REQUIRED_COLUMNS)
    assert f["timestamp"].dtype == np.dtype("datetime64[ns]")
    assert pd.api.types.is_string_dtype(f["zone"]) and isinstance(f["zone"].iloc[0], str)
    for col in ("hour", "occupied", "hvac_on"):
        assert f[col].dtype == np.int64
    for col in ("outdoor_temp_c", "direct_solar_w_m2", "zone_rh_pct", "zone_temp_c", "action", "reheat_kwh"):
        assert f[col].dtype == np.float64
    assert list(f.index) == list(range(192))
    assert list(f["zone"]) == [ZONES[0]] * 96 + [ZONES[1]] * 96
    assert f.groupby("zone")["timestamp"].apply(lambda s: s.is_monotonic_increasing).all()
    expected = frame.set_index(["zone", "timestamp"])["zone_temp_c"]
    got = f.assign(timestamp=f["timestamp"].dt.strftime("%Y-%m-%d %H:%M")).set_index(["zone", "timestamp"])
    pd.testing.assert_series_equal(got["zone_temp_c"], expected.loc[got.index], check_names=False)
    # origins point at the CSV lines the rows came from
    first = t.origins.iloc[0]
    assert first["file"] == "sample.csv"
    assert shuffled.index.get_loc(0) + 2 == first["line"]


def test_sources_path_buffer_text_bom_crlf_seconds(tmp_path, frame):
    data = to_bytes(frame)
    path = tmp_path / "logs.csv"
    path.write_bytes(data)
    assert load_logs(path).source == str(path)
    assert load_logs(str(path), name="x.csv").source == "x.csv"
    upload = io.BytesIO(data)
    upload.name = "upload.csv"  # like a Streamlit UploadedFile
    assert load_logs(upload).source == "upload.csv"
    assert load_logs(io.StringIO(data.decode())).n_rows == 192
    bom_crlf = b"\xef\xbb\xbf" + data.replace(b"\n", b"\r\n")
    assert load_logs(bom_crlf).n_rows == 192
    seconds = data.decode().replace(":00,", ":00:00,").replace(":15,", ":15:00,")
    assert load_logs(seconds.encode()).n_rows == 192
    assert load_logs(data + b"\n\n").n_rows == 192  # trailing blank lines are tolerated


def test_optional_and_extension_columns_kept(frame):
    df = frame.assign(fan_kwh=0.1, x_site_note="ok")
    t = load_logs(to_bytes(df))
    assert t.frame["fan_kwh"].dtype == np.float64
    assert list(t.frame.columns[-2:]) == ["fan_kwh", "x_site_note"]
    assert t.optional_columns == ["fan_kwh"] and t.extension_columns == ["x_site_note"]


def test_zone_names_match_case_insensitively(frame):
    df = frame.assign(zone=frame["zone"].str.upper())  # EnergyPlus output often upper-cases names
    t = load_logs(to_bytes(df), zones=ZONES)
    assert t.zones == sorted(ZONES)


def test_summary_figures(table):
    assert table.zones == sorted(ZONES)
    assert table.start == pd.Timestamp("2017-01-01 00:00") and table.end == pd.Timestamp("2017-01-01 23:45")
    assert table.n_rows == 192 and table.n_steps == {ZONES[0]: 96, ZONES[1]: 96}
    assert table.days == pytest.approx(1.0)
    assert table.hvac_on_share == pytest.approx(56 / 96)  # 06:00-20:00
    s = table.summary()
    assert s["zones"] == sorted(ZONES) and s["n_zones"] == 2
    assert (s["start"], s["end"]) == ("2017-01-01 00:00", "2017-01-01 23:45")
    assert s["rows"] == 192 and s["steps_per_zone"] == {ZONES[0]: 96, ZONES[1]: 96}
    assert s["hvac_on_rows"] == 112 and s["hvac_on_rows_per_zone"] == {ZONES[0]: 56, ZONES[1]: 56}
    assert s["optional_columns"] == [] and s["extension_columns"] == []
    assert s["source"] == "sample.csv" and s["days"] == pytest.approx(1.0)
    json.dumps(s)  # serialisable as it is
    assert repr(table) == "LogTable(source='sample.csv', zones=2, rows=192, 2017-01-01 00:00 to 2017-01-01 23:45)"


def test_zone_frame_and_unknown_zone(table):
    zf = table.zone_frame(ZONES[1])
    assert len(zf) == 96 and set(zf["zone"]) == {ZONES[1]} and list(zf.index) == list(range(96))
    with pytest.raises(UnknownZoneError, match=r"zone 'Nope' is not in the logs.*'Core_ZN', 'Perimeter_ZN_1'"):
        table.zone_frame("Nope")
    with pytest.raises(KeyError):  # an UnknownZoneError is a KeyError
        to_arrays(table, "Nope")


def test_to_arrays_filters_by_zone_and_hvac(table):
    a = to_arrays(table, ZONES[0])
    b = to_arrays(table, ZONES[1])
    assert a.states.shape == (56, 6) and a.states.dtype == np.float64
    assert len(a) == 56 and a.n_excluded == 40 and a.zone == ZONES[0]
    assert a.hvac_on.dtype == bool and a.hvac_on.all()
    assert a.timestamps.dtype == np.dtype("datetime64[ns]")
    # each zone gets its own rows (the published code gave every zone the same ones)
    assert not np.array_equal(a.states, b.states)
    assert np.allclose(a.actions, 0.3) and np.allclose(b.actions, 0.4)
    zf = table.zone_frame(ZONES[1])
    on = zf["hvac_on"] == 1
    np.testing.assert_array_equal(b.states, zf.loc[on, list(STATE_NAMES)].to_numpy())
    np.testing.assert_array_equal(b.reheat_kwh, zf.loc[on, "reheat_kwh"].to_numpy())
    np.testing.assert_array_equal(b.cooling_kwh, zf.loc[on, "cooling_kwh"].to_numpy())
    full = to_arrays(table, ZONES[1], include_hvac_off=True)
    assert len(full) == 96 and full.n_excluded == 0 and (~full.hvac_on).sum() == 40
    assert (np.diff(full.timestamps) == np.timedelta64(15, "m")).all()


def test_concat_zones_and_consecutive_periods():
    week1 = load_logs(to_bytes(make_frame(days=1)), name="a.csv")
    week2 = load_logs(to_bytes(make_frame(days=1, start="2017-01-02", seed=1)), name="b.csv")
    other = load_logs(to_bytes(make_frame(zones=("Plenum",), days=2)), name="c.csv")
    t = LogTable.concat([week1, week2, other])
    assert t.n_steps == {"Core_ZN": 192, "Perimeter_ZN_1": 192, "Plenum": 192}
    assert t.source == "a.csv, b.csv, c.csv" and t.days == pytest.approx(2.0)
    assert t.frame["timestamp"].is_monotonic_increasing is False  # sorted by zone, then time
    assert list(t.frame.index) == list(range(576))
    assert LogTable.concat([week1]) is week1


def test_concat_reports_duplicates_and_gaps_across_files():
    a = load_logs(to_bytes(make_frame(days=1)), name="a.csv")
    b = load_logs(to_bytes(make_frame(days=1, seed=3)), name="b.csv")
    with pytest.raises(
        LogValidationError,
        match=r"b\.csv, line 2: duplicate row: zone 'Core_ZN' at "
        r"2017-01-01 00:00 is also on a\.csv, line 2",
    ):
        LogTable.concat([a, b])
    later = load_logs(to_bytes(make_frame(days=1, start="2017-01-03")), name="c.csv")
    with pytest.raises(
        LogValidationError,
        match=r"c\.csv, line 2, column 'timestamp': zone 'Core_ZN': 1455 min "
        r"from 2017-01-01 23:45 \(a\.csv, line 97\) to 2017-01-03 00:00",
    ):
        LogTable.concat([a, later])


def test_from_frame_and_to_csv_round_trip(table):
    text = table.to_csv()
    again = load_logs(text.encode(), name="again.csv")
    pd.testing.assert_frame_equal(again.frame, table.frame)
    pd.testing.assert_frame_equal(LogTable.from_frame(table.frame).frame, table.frame)


def test_check_logs(tmp_path, frame):
    path = tmp_path / "ok.csv"
    path.write_bytes(to_bytes(frame))
    t, issues = check_logs(path, zones=ZONES)
    assert t is not None and issues == []
    t, issues = check_logs(tmp_path / "missing.csv")
    assert t is None and "cannot read the file" in issues[0].message
    bad = tmp_path / "bad.csv"
    bad.write_bytes(set_cell(3, "zone_rh_pct", 104.2)(frame))
    t, issues = check_logs(bad)
    assert t is None
    assert issues == [LogIssue(str(bad), 5, "zone_rh_pct", "104.2 is above the maximum 100 (%)")]


def test_load_is_fast_for_two_weeks_of_22_zones():
    data = to_bytes(make_frame(zones=[f"Zone_{k}" for k in range(22)], days=15))
    load_logs(data)  # warm-up
    t0 = time.perf_counter()
    t = load_logs(data)
    elapsed = time.perf_counter() - t0
    assert t.n_rows == 22 * 96 * 15
    assert elapsed < 2.0, f"{elapsed:.2f} s"  # about 0.2 s; generous for shared CI machines


# --------------------------------------------------------------------------------------------------------------
# Invalid logs: one case per kind of error
# --------------------------------------------------------------------------------------------------------------

INVALID = [
    (
        "missing column",
        lambda df: to_bytes(df.drop(columns=["zone_rh_pct", "hour"])),
        r"sample\.csv, line 1: missing required columns 'hour', 'zone_rh_pct'",
    ),
    (
        "misspelled header",
        lambda df: to_bytes(df.rename(columns={"zone_rh_pct": "zone_rh"})),
        r"column 'zone_rh' is not expected; did you mean 'zone_rh_pct'\?",
    ),
    (
        "upper-case header",
        lambda df: to_bytes(df.rename(columns={"zone": "Zone"})),
        r"column 'Zone' is not expected; did you mean 'zone'\? \(column names are lower-case\)",
    ),
    (
        "unexpected column",
        lambda df: to_bytes(df.assign(comment="a")),
        r"column 'comment' is not expected; .*start with 'x_'",
    ),
    (
        "repeated column",
        replace_text("timestamp,zone,", "timestamp,zone,zone,"),
        r"line 1: column 'zone' appears more than once \(columns 2 and 3\)",
    ),
    (
        "non-numeric",
        set_cell(5, "zone_temp_c", "abc"),
        r"sample\.csv, line 7, column 'zone_temp_c': 'abc' is not a number",
    ),
    (
        "decimal comma",
        set_cell(5, "zone_temp_c", "21,5"),
        r"line 7, column 'zone_temp_c': '21,5' is not a number \(use '\.' as the decimal point\)",
    ),
    ("blank cell", set_cell(2, "outdoor_temp_c", ""), r"sample\.csv, line 4, column 'outdoor_temp_c': blank cell"),
    ("NaN cell", set_cell(2, "reheat_kwh", "NaN"), r"line 4, column 'reheat_kwh': 'NaN' marks missing data"),
    ("blank zone", set_cell(2, "zone", ""), r"line 4, column 'zone': blank cell"),
    ("infinite", set_cell(2, "cooling_kwh", "inf"), r"line 4, column 'cooling_kwh': 'inf' is not a finite"),
    (
        "duplicate",
        lambda df: to_bytes(pd.concat([df, df.iloc[[3]]])),
        r"line 194: duplicate row: zone 'Core_ZN' at 2017-01-01 00:45 is also on line 5",
    ),
    (
        "gap",
        _drop_row(10),
        r"line 12, column 'timestamp': zone 'Core_ZN': 30 min from 2017-01-01 02:15 \(line 11\) to "
        r"2017-01-01 02:45; expected 15-minute steps \(1 step missing\)",
    ),
    (
        "irregular step",
        set_cell(10, "timestamp", "2017-01-01 02:35"),
        r"line 12, column 'timestamp': zone 'Core_ZN': 20 min from 2017-01-01 02:15 \(line 11\) to "
        r"2017-01-01 02:35; expected 15-minute steps \(irregular step\)",
    ),
    (
        "bad timestamp",
        set_cell(0, "timestamp", "01/01/2017 00:00"),
        r"line 2, column 'timestamp': '01/01/2017 00:00' is not a timestamp in the expected format "
        r"YYYY-MM-DD HH:MM",
    ),
    (
        "humidity over 100",
        set_cell(15, "zone_rh_pct", 104.2),
        r"sample\.csv, line 17, column 'zone_rh_pct': 104\.2 is above the maximum 100 \(%\)",
    ),
    ("flag not 0/1", set_cell(3, "occupied", 2), r"line 5, column 'occupied': 2 is not 0 or 1"),
    ("flag as text", set_cell(3, "hvac_on", "yes"), r"line 5, column 'hvac_on': 'yes' is not 0 or 1"),
    (
        "fraction over 1",
        set_cell(3, "action", 1.5),
        r"line 5, column 'action': 1\.5 is above the maximum 1 \(fraction\)",
    ),
    (
        "negative energy",
        set_cell(3, "reheat_kwh", -0.3),
        r"line 5, column 'reheat_kwh': -0\.3 is below the minimum 0 \(kWh\): energy cannot be negative",
    ),
    (
        "solar below 0",
        set_cell(3, "direct_solar_w_m2", -5),
        r"column 'direct_solar_w_m2': -5 is below the minimum 0 \(W/m2\)",
    ),
    ("hour not whole", set_cell(3, "hour", 0.5), r"line 5, column 'hour': 0\.5 is not a whole number"),
    (
        "hour mismatch",
        set_cell(30, "hour", 5),
        r"line 32, column 'hour': hour 5 does not match the timestamp 2017-01-01 07:30 \(hour 7\)",
    ),
    (
        "unknown zone",
        set_cell(100, "zone", "Perimeter_ZN_2"),
        r"line 102, column 'zone': zone 'Perimeter_ZN_2' is not a zone of the building \(1 row, the first on "
        r"this line\); did you mean 'Perimeter_ZN_1'\? the building's zones are 'Core_ZN', 'Perimeter_ZN_1'",
    ),
    ("empty file", lambda df: b"", r"sample\.csv: the file is empty"),
    ("blank file", lambda df: b"\xef\xbb\xbf \n\n", r"the file is empty"),
    ("header only", lambda df: to_bytes(df.iloc[:0]), r"sample\.csv: the file has a header but no data rows"),
    (
        "semicolons",
        lambda df: df.to_csv(index=False, sep=";").encode(),
        r"line 1: the header is one field containing ';': the file seems to be separated by ';'",
    ),
    ("tabs", lambda df: df.to_csv(index=False, sep="\t").encode(), r"separated by a tab; .*comma-separated"),
    (
        "latin-1",
        lambda df: to_bytes(df).replace(b"Core_ZN", b"K\xfcche", 1),
        r"line 2, column 'zone': byte 0xFC \('\u00fc' in Windows-1252\) is not valid UTF-8.*must be UTF-8",
    ),
    ("utf-16", lambda df: to_bytes(df).decode().encode("utf-16"), r"UTF-16 encoded; it must be UTF-8"),
    ("zip", _zip, r"sample\.csv: the file is binary, not a CSV text file: it looks like a ZIP archive"),
    ("pickle", lambda df: pickle.dumps(Trap()), r"binary.*pickle"),
    ("NUL bytes", lambda df: to_bytes(df).replace(b"Core_ZN", b"Core\x00ZN"), r"binary.*: it contains NUL bytes"),
    (
        "extra field",
        edit_lines(lambda ls: ls[:5] + [ls[5] + ",1"] + ls[6:]),
        r"line 6: the line has 13 fields but the header has 12 columns",
    ),
    (
        "missing field",
        edit_lines(lambda ls: ls[:5] + [ls[5].rsplit(",", 1)[0]] + ls[6:]),
        r"line 6: the line has 11 fields but the header has 12 columns",
    ),
    ("blank line", edit_lines(lambda ls: ls[:5] + [""] + ls[5:]), r"line 6: the line is empty"),
]


@pytest.mark.parametrize(("mutate", "match"), [c[1:] for c in INVALID], ids=[c[0] for c in INVALID])
def test_invalid_logs_are_reported(frame, mutate, match):
    data = mutate(frame)
    with pytest.raises(LogValidationError, match=match) as info:
        load_logs(data, name="sample.csv", zones=ZONES)
    err = info.value
    assert err.issues and all(isinstance(i, LogIssue) for i in err.issues)
    assert err.n_issues >= len(err.issues)


@pytest.mark.parametrize(
    "mutate",
    [set_cell(2, "zone", ""), set_cell(2, "timestamp", "soon"), set_cell(2, "zone_rh_pct", 140)],
    ids=["blank zone", "bad timestamp", "bad value"],
)
def test_one_defect_no_knock_on_issues(frame, mutate):
    """A row with a bad cell is still a step of its zone: no gap or duplicate is reported because of it."""
    with pytest.raises(LogValidationError) as info:
        load_logs(mutate(frame), zones=ZONES)
    assert info.value.n_issues == 1, str(info.value)


def test_pickles_are_never_unpickled(frame):
    UNPICKLED.clear()
    with pytest.raises(LogValidationError):
        load_logs(pickle.dumps(Trap(), protocol=2))
    with pytest.raises(LogValidationError):
        load_logs(pickle.dumps([Trap(), frame], protocol=0))  # text protocol: refused as a CSV, not loaded
    assert UNPICKLED == []


def test_single_defect_gives_single_issue(frame):
    with pytest.raises(LogValidationError) as info:
        load_logs(set_cell(15, "zone_rh_pct", 104.2)(frame), name="sample.csv")
    assert str(info.value) == "sample.csv, line 17, column 'zone_rh_pct': 104.2 is above the maximum 100 (%)"
    assert info.value.issues == [LogIssue("sample.csv", 17, "zone_rh_pct", "104.2 is above the maximum 100 (%)")]


def test_all_issues_collected_capped_and_sorted(frame):
    df = frame.astype({"zone_rh_pct": object, "action": object})
    df.loc[10:159, "zone_rh_pct"] = 101.0  # 150 rows
    df.loc[2, "action"] = "x"
    df.loc[1, "zone_temp_c"] = 99.0
    with pytest.raises(LogValidationError) as info:
        load_logs(to_bytes(df), name="s.csv")
    err = info.value
    assert err.n_issues == 152
    assert len(err.issues) == 102  # 100 of the humidity issues are recorded, all are counted
    rows = [i.row for i in err.issues]
    assert rows == sorted(rows) and rows[:3] == [3, 4, 12]
    text = str(err)
    assert text.startswith("152 problems in the log:\n  s.csv, line 3, column 'zone_temp_c': 99.0 is above")
    assert text.endswith("  ... and 132 more") and text.count("\n") == 21
    assert pickle.loads(pickle.dumps(err)).n_issues == 152


def test_issues_of_several_kinds_in_one_report(frame):
    df = frame.rename(columns={"zone_temp_c": "zone_temp"}).astype({"occupied": object})
    df.loc[4, "occupied"] = 3
    with pytest.raises(LogValidationError) as info:
        load_logs(to_bytes(df), name="s.csv")
    text = str(info.value)
    assert "column 'zone_temp' is not expected; did you mean 'zone_temp_c'?" in text
    assert "missing required" not in text  # the misspelled name is reported once, with its fix
    assert "s.csv, line 6, column 'occupied': 3 is not 0 or 1" in text


# --------------------------------------------------------------------------------------------------------------
# Documentation
# --------------------------------------------------------------------------------------------------------------


def test_doc_describes_every_column():
    doc = DOC.read_text(encoding="utf-8")
    assert format_table_markdown() in doc  # the table in the doc is the rendering of the schema
    for name in ALL_COLUMNS:
        assert f"`{name}`" in doc


def test_doc_example_is_a_valid_log():
    doc = DOC.read_text(encoding="utf-8")
    example = doc.split("```csv\n", 1)[1].split("```", 1)[0]
    t = load_logs(example.encode(), name="example.csv")
    assert t.n_rows >= 4
