"""The coarse-meter study of docs/IMPORT.md on one simulated day of B_SF: both spread rules keep the day's gas,
and read daily the heating proxy comes nearer the simulated per-step gas than the even spread."""

from __future__ import annotations

from bsel.experiments.meter_spread import meter_spread_study, spread_markdown


def test_one_day_of_b_sf():
    table = meter_spread_study(["B_SF"], "01-10", 1, [1, 24])
    assert list(table["hours"]) == [1, 24] and (table["gas_kwh"] > 0).all()
    # each rule's total against the simulated one: float64 sums of 96 steps, rounding far below 1e-12
    assert (table["kept"] < 1e-12).all()
    daily = table[table["hours"] == 24].iloc[0]
    assert 0 < daily["heating"] < daily["even"]
    assert "| B_SF | 24 h |" in spread_markdown(table, "01-10", 1)
