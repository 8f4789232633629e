"""Building meters in a trend import: a 15-minute electricity meter and hourly or daily gas give the right step
totals (each reading interval's energy kept) spread by the stated rule; without meters, or without the points to
derive a zone's reheat, the import report and the selection name the zones whose credit rests on the model alone,
and no missing column is read as zero."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from bsel.buildings import get_building
from bsel.cli import app
from bsel.energy import CARRIER_GROUPS, group_column
from bsel.logs.credit_basis import NOT_LOGGED, zones_without_meter_credit
from bsel.logs.errors import TrendImportError
from bsel.logs.importer import ImportConfig, import_trends
from bsel.logs.meters import HEATING_BASE_C, heating_proxy, spread_by_weights
from bsel.logs.resample import StepValues

sys.path.insert(0, str(Path(__file__).parent))
from trend_export import TZ, export_trends  # noqa: E402

ABSENT = ("district_heating", "district_cooling", "other_fuels")
STEPS = 192  # two days of 15-minute steps
OFF = range(20, 28)  # steps with every air loop off (05:00-07:00 of the first day)


@pytest.fixture(scope="module")
def spec():
    return get_building("B_SF")


@pytest.fixture(scope="module")
def model(spec):
    return spec.load()


def records(model) -> pd.DataFrame:
    """Runner-like records of every zone: outdoor temperature rising from 8 to 23.3 degC (heating degrees for the
    first 125 steps, none after), the air loops off for two hours, gas and electricity varying from step to step."""
    stamps = pd.date_range("2017-01-10 00:00", periods=STEPS, freq="15min")
    zones = model.zone_names
    nz = len(zones)
    k = np.repeat(np.arange(STEPS), nz)
    frame = pd.DataFrame({"timestamp": np.repeat(stamps.values, nz), "zone": np.tile(zones, STEPS)})
    frame["outdoor_temp_c"] = 8.0 + 0.08 * k
    frame["direct_solar_w_m2"] = 0.0
    frame["hour"] = np.repeat(stamps.hour.values, nz)
    frame["zone_rh_pct"] = 40.0
    frame["zone_temp_c"] = 21.0 + 0.01 * (k % 11)
    frame["occupied"] = 1
    on = ~np.isin(k, list(OFF))
    frame["hvac_on"] = on.astype(int)
    frame["action"] = np.where(on, 0.3, 0.0)
    frame["reheat_kwh"] = 0.1
    frame["cooling_kwh"] = 0.2
    frame["fan_kwh"] = 0.05
    frame["heating_setpoint_c"] = 21.0
    frame["cooling_setpoint_c"] = 24.0
    frame["supply_air_kg_s"] = 0.3
    for g in CARRIER_GROUPS:
        frame[group_column(g)] = 0.0
    frame["zone_electricity_kwh"] = 0.3 + 0.01 * (k % 7) + 0.001 * np.tile(np.arange(nz), STEPS)
    frame["zone_natural_gas_kwh"] = 0.2 + 0.05 * (k % 5)
    return frame


def truth(frame: pd.DataFrame, column: str) -> np.ndarray:
    """``[K]`` the building's energy of each step (the sum over the zones, what the meter reads)."""
    return frame.groupby("timestamp", sort=True)[column].sum().to_numpy()


def keep_readings(path: Path, point: str, every: str) -> None:
    """Blank a meter's samples in a wide export except those on the hour (``every="hour"``) or at midnight."""
    frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    minute = frame["Timestamp"].str[14:16]
    keep = minute == "00" if every == "hour" else frame["Timestamp"].str[11:16] == "00:00"
    frame.loc[~keep, point] = ""
    frame.to_csv(path, index=False)


def drop_points(path: Path, pmap: Path, suffixes: tuple[str, ...]) -> None:
    """Remove the points ending with any of ``suffixes`` from a wide export and its point map."""
    frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    frame.drop(columns=[c for c in frame.columns if c.endswith(suffixes)]).to_csv(path, index=False)
    rows = [r for r in csv.DictReader(pmap.open()) if not r["point"].endswith(suffixes)]
    with pmap.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def building_steps(table, column: str) -> np.ndarray:
    return table.frame.groupby("timestamp", sort=True)[column].sum().to_numpy()


@pytest.fixture
def export(model, tmp_path):
    frame = records(model)
    files, pmap = export_trends(frame, model, "wide", tmp_path)
    return frame, files[0], pmap


# ---------------------------------------------------------------------------------------------- the spreading


def _reference(t, cum, n, step_h, weights, observed) -> np.ndarray:
    """The rule of :func:`spread_by_weights` written out over the full [intervals, steps] overlap matrix."""
    bounds = np.arange(n + 1) * step_h
    energy, span = np.diff(cum), np.diff(t)
    ov = np.clip(np.minimum(bounds[None, 1:], t[1:, None]) - np.maximum(bounds[None, :-1], t[:-1, None]), 0, None)
    out = np.zeros(n)
    for i in range(len(energy)):
        on = ov[i] > 0
        w = np.where(on, weights * ov[i], 0.0)
        inside = t[i] >= bounds[0] and t[i + 1] <= bounds[-1]
        if span[i] > step_h and inside and observed[on].all() and np.isfinite(w[on]).all() and w[on].sum() > 0:
            out += energy[i] * w / w[on].sum()
        else:
            out += energy[i] * ov[i] / span[i]
    return out


def test_spread_by_weights_keeps_each_interval_and_follows_the_weights():
    """Readings every 50 minutes from 00:07, off the step bounds: the intervals wholly over observed steps are
    spread by weight x overlap and keep their energy; the others, and an interval without weight, stay even."""
    step_h, n = 0.25, 16
    t = 7 / 60 + np.arange(5) * 50 / 60  # 00:07, 00:57, 01:47, 02:37, 03:27
    cum = 100.0 + np.concatenate([[0.0], np.cumsum([3.0, 5.0, 2.0, 4.0])])
    bounds = np.arange(n + 1) * step_h
    observed = (bounds[:-1] >= t[0]) & (bounds[1:] <= t[-1])  # steps 1-12, as to_steps marks them
    even = np.where(observed, np.diff(np.interp(bounds, t, cum)), np.nan)
    sv = StepValues(even.copy(), observed.copy(), observed.copy(), readings=(t, cum))
    weights = np.arange(1.0, n + 1)
    weights[8:12] = 0.0  # 02:00-03:00: the interval 01:47-02:37 keeps weight only in 01:45-02:00
    # the first and last intervals touch the unobserved steps 00:00-00:15 and 03:15-03:30: even
    assert spread_by_weights(sv, weights, step_h) == 2
    ref = _reference(t, cum, n, step_h, weights, observed)
    # float64 sums of a few terms per step: rounding far below 1e-12 relative on any CPU
    np.testing.assert_allclose(sv.values[observed], ref[observed], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(sv.values[observed].sum(), even[observed].sum(), rtol=1e-12)
    assert sv.values[7] > even[7] and np.all(sv.values[observed] >= 0)
    assert np.isnan(sv.values[~observed]).all()


def test_spread_even_where_the_weights_are_zero_or_unknown():
    step_h, n = 0.25, 8
    t = np.array([0.0, 1.0, 2.0])
    cum = np.array([0.0, 4.0, 10.0])
    sv = StepValues(np.repeat([1.0, 1.5], 4), np.ones(n, bool), np.ones(n, bool), readings=(t, cum))
    weights = np.array([0, 0, 0, 0, 1, np.nan, 1, 1], dtype=float)
    assert spread_by_weights(sv, weights, step_h) == 0
    np.testing.assert_array_equal(sv.values, np.repeat([1.0, 1.5], 4))


def test_heating_proxy():
    t = np.array([10.0, 18.0, 25.0, 8.0])
    on = np.array([[1, 1], [1, 1], [1, 0], [1, 0]], dtype=float)
    np.testing.assert_allclose(heating_proxy(t, on), [HEATING_BASE_C - 10.0, 0.0, 0.0, 0.5 * (HEATING_BASE_C - 8)])


# ------------------------------------------------------------------------------------------- the import itself


def test_15_minute_electricity_and_hourly_gas(model, export):
    frame, path, pmap = export
    keep_readings(path, "MAIN/GAS-KBTU", "hour")
    result = import_trends([path], pmap, model, ImportConfig(TZ, absent_carriers=ABSENT))
    table = result.logs[0]
    assert result.report.segments[0][2] == STEPS
    # electricity read every 5 minutes: every step's total is the meter's (kWh differences of readings near
    # 1000 kWh: float64 rounding of a few ulps, far below 1e-9 relative on any CPU)
    np.testing.assert_allclose(
        building_steps(table, "zone_electricity_kwh"), truth(frame, "zone_electricity_kwh"), rtol=1e-9
    )
    gas = building_steps(table, "zone_natural_gas_kwh")
    hours = truth(frame, "zone_natural_gas_kwh").reshape(-1, 4).sum(axis=1)
    # every hour keeps its reading's energy (kBtu -> kWh conversions and sums of 4 steps: rounding << 1e-9)
    np.testing.assert_allclose(gas.reshape(-1, 4).sum(axis=1), hours, rtol=1e-9)
    np.testing.assert_allclose(gas.sum(), hours.sum(), rtol=1e-9)
    # ... spread in proportion to the heating proxy, evenly in an hour without heating degrees or with the loops off
    f = table.frame.groupby("timestamp", sort=True)
    proxy = heating_proxy(f["outdoor_temp_c"].first().to_numpy(), f["hvac_on"].mean().to_numpy()).reshape(-1, 4)
    share = gas.reshape(-1, 4) / hours[:, None]
    for h in range(len(hours)):
        want = proxy[h] / proxy[h].sum() if proxy[h].sum() > 0 else np.full(4, 0.25)
        np.testing.assert_allclose(share[h], want, rtol=1e-9, atol=1e-12, err_msg=f"hour {h}")
    assert (proxy.sum(axis=1) > 0).sum() >= 20 and (proxy.sum(axis=1) == 0).sum() >= 10  # both regimes tested
    assert table.frame["x_spread"].eq("zone_natural_gas_kwh").all()  # gas spread, electricity not
    rules = {c.column: c for c in result.report.columns}
    assert "heating proxy" in rules["zone_natural_gas_kwh"].rule
    assert rules["zone_natural_gas_kwh"].spread_steps == STEPS * len(model.zone_names)
    assert rules["zone_electricity_kwh"].spread_steps == 0
    assert result.report.model_only_zones == {}


@pytest.mark.parametrize("rule", ["heating", "even"])
def test_daily_gas(model, export, rule):
    frame, path, pmap = export
    keep_readings(path, "MAIN/GAS-KBTU", "day")
    result = import_trends([path], pmap, model, ImportConfig(TZ, absent_carriers=ABSENT, meter_spread=rule))
    table = result.logs[0]
    gas = building_steps(table, "zone_natural_gas_kwh").reshape(2, 96)
    days = truth(frame, "zone_natural_gas_kwh").reshape(2, 96).sum(axis=1)
    np.testing.assert_allclose(gas.sum(axis=1), days, rtol=1e-9)  # each day's reading kept
    if rule == "even":
        np.testing.assert_allclose(gas, np.repeat(days[:, None] / 96, 96, axis=1), rtol=1e-9)
        assert "spread evenly" in {c.column: c.rule for c in result.report.columns}["zone_natural_gas_kwh"]
    else:
        f = table.frame.groupby("timestamp", sort=True)
        proxy = heating_proxy(f["outdoor_temp_c"].first().to_numpy(), f["hvac_on"].mean().to_numpy()).reshape(2, 96)
        np.testing.assert_allclose(gas / days[:, None], proxy / proxy.sum(axis=1, keepdims=True), rtol=1e-9, atol=1e-15)
        assert np.all(gas[0, list(OFF)] == 0) and np.all(gas[1, 30:] == 0)  # loops off; above 18 degC outdoors


def test_export_without_meters_states_the_absence_and_names_every_zone(model, export):
    frame, path, pmap = export
    drop_points(path, pmap, ("MAIN/ELEC-KWH", "MAIN/GAS-KBTU"))
    result = import_trends([path], pmap, model, ImportConfig(TZ, absent_carriers=ABSENT))
    table = result.logs[0]
    for g in ("electricity", "natural_gas"):
        assert group_column(g) not in table.frame.columns  # not written, never zeros
        assert f"no meter_{g} point" in result.report.absent[group_column(g)]
    assert (table.frame[group_column("district_heating")] == 0).all()  # stated absent: a stated 0
    only = result.report.model_only_zones
    assert sorted(only) == sorted(model.zone_names)
    assert all("zone_electricity_kwh not written (no meter_electricity point" in why for why in only.values())
    text = result.report.to_text()
    assert "rests on the model alone (15)" in text and "no meter_natural_gas point" in text
    # the selection's view of the same logs
    without = zones_without_meter_credit(table, "site")
    assert sorted(without) == sorted(model.zone_names)
    assert "no zone_electricity_kwh" in without["Core_mid"] and "no zone_natural_gas_kwh" in without["Core_mid"]
    assert zones_without_meter_credit(table, "heating") == {}  # the thesis reward needs no meter


def test_zone_without_discharge_temperature_is_left_out_and_named(model, export):
    frame, path, pmap = export
    drop_points(path, pmap, ("/Core_mid/DA-T",))
    result = import_trends([path], pmap, model, ImportConfig(TZ, absent_carriers=ABSENT))
    table = result.logs[0]
    assert "Core_mid" not in table.zones and len(table.zones) == len(model.zone_names) - 1
    only = result.report.model_only_zones
    assert only["Core_mid"].startswith("left out of the logs: no discharge_temp point")
    # B_SF's reheat is electric: without Core_mid's, the electricity meter cannot be split; gas still can
    assert group_column("electricity") not in table.frame.columns
    assert "reheat of Core_mid" in result.report.absent[group_column("electricity")]
    # ... split over all 15 boxes by their air flow (equal here): the 14 logged zones hold 14/15 of the meter
    np.testing.assert_allclose(
        building_steps(table, "zone_natural_gas_kwh"), truth(frame, "zone_natural_gas_kwh") * 14 / 15, rtol=1e-9
    )
    assert sorted(only) == sorted(model.zone_names)
    assert "zone_electricity_kwh not written" in only["Core_top"]
    without = zones_without_meter_credit(table, "site", building_zones=model.zone_names)
    assert without["Core_mid"] == NOT_LOGGED and "no zone_electricity_kwh" in without["Core_top"]


def test_no_zone_with_reheat_points_is_an_error(model, export):
    frame, path, pmap = export
    drop_points(path, pmap, ("/DA-T",))
    with pytest.raises(TrendImportError, match=r"no point of role 'discharge_temp' for zone 'Core_mid'"):
        import_trends([path], pmap, model, ImportConfig(TZ, absent_carriers=ABSENT))


def test_bad_spread_rule_is_an_input_error():
    with pytest.raises(TrendImportError, match="meter_spread.*'hourly' is not a spread rule"):
        ImportConfig(TZ, meter_spread="hourly")


def test_bsel_logs_import_takes_the_spread_rule_and_prints_the_zones(model, export, tmp_path):
    frame, path, pmap = export
    keep_readings(path, "MAIN/GAS-KBTU", "hour")
    base = ["logs", "import", str(path), "--map", str(pmap), "-b", "B_SF", "--timezone", TZ]
    base += [x for c in ABSENT for x in ("--absent-carrier", c)]
    runner = CliRunner()
    result = runner.invoke(app, [*base, "--meter-spread", "even", "--out", str(tmp_path / "out" / "logs.csv")])
    assert result.exit_code == 0, result.output
    assert "zone_natural_gas_kwh: the building's natural_gas meter" in result.output
    assert "spread evenly over its steps" in result.output
    drop_points(path, pmap, ("MAIN/ELEC-KWH",))
    result = runner.invoke(app, [*base, "--out", str(tmp_path / "out2" / "logs.csv")])
    assert result.exit_code == 0, result.output
    assert "zones whose credit under the whole-building objectives rests on the model alone (15):" in result.output
    bad = runner.invoke(app, [*base, "--meter-spread", "hourly", "--out", str(tmp_path / "x.csv")])
    assert bad.exit_code == 2 and "'hourly' is not a spread rule" in bad.output
