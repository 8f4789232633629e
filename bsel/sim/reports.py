"""Reading EnergyPlus's own reports, the independent reference for bsel's energy accounting."""

from __future__ import annotations

import csv
from pathlib import Path

from bsel.energy import CARRIERS, END_USES

__all__ = ["read_end_use_table"]

KWH_PER_GJ = 1e9 / 3.6e6
#: column headers of the end-use table, per carrier key
_HEADER_BY_CARRIER = {
    "electricity": "Electricity",
    "natural_gas": "Natural Gas",
    "gasoline": "Gasoline",
    "diesel": "Diesel",
    "coal": "Coal",
    "fuel_oil_1": "Fuel Oil No 1",
    "fuel_oil_2": "Fuel Oil No 2",
    "propane": "Propane",
    "other_fuel_1": "Other Fuel 1",
    "other_fuel_2": "Other Fuel 2",
    "district_cooling": "District Cooling",
    "district_heating_water": "District Heating Water",
    "district_heating_steam": "District Heating Steam",
}
#: row labels of the end-use table, per end-use key
_ROW_BY_END_USE = {
    "heating": "Heating",
    "cooling": "Cooling",
    "fans": "Fans",
    "pumps": "Pumps",
    "heat_rejection": "Heat Rejection",
    "humidification": "Humidification",
    "heat_recovery": "Heat Recovery",
}


def read_end_use_table(out_dir: str | Path) -> dict[tuple[str, str], float]:
    """The HVAC rows of the "End Uses" table of ``eplustbl.csv`` (a run patched with ``end_use_report=True``).

    Returns ``{(end_use_key, carrier_group): kWh}`` over the run period, for every HVAC end use and carrier group
    (:mod:`bsel.energy`). Raises ``FileNotFoundError`` / ``ValueError`` naming the file when the table is absent.
    """
    path = Path(out_dir) / "eplustbl.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no end-use table (patch with end_use_report=True and keep the output)")
    rows = list(csv.reader(path.read_text(errors="replace").splitlines()))
    try:
        start = next(i for i, r in enumerate(rows) if r and r[0].strip() == "End Uses")
    except StopIteration:
        raise ValueError(f"{path}: no 'End Uses' table") from None
    header = next(r for r in rows[start + 1 :] if len(r) > 2)
    columns = {h.split("[")[0].strip(): j for j, h in enumerate(header)}
    unit_gj = all("[GJ]" in h for h in header[2:] if h and "Water [m3]" not in h)
    if not unit_gj:
        raise ValueError(f"{path}: expected the end-use table in GJ, got headers {header[2:]}")
    out = {(e.key, c.group): 0.0 for e in END_USES for c in CARRIERS}
    labels = {v: k for k, v in _ROW_BY_END_USE.items()}
    for row in rows[start + 2 :]:
        if len(row) < 3:
            continue
        label = row[1].strip()
        if label == "Total End Uses":
            break
        if label not in labels:
            continue
        for carrier in CARRIERS:
            j = columns[_HEADER_BY_CARRIER[carrier.key]]
            out[(labels[label], carrier.group)] += float(row[j]) * KWH_PER_GJ
    return out
