"""Units of BMS trend points: parsed and converted with ``pint``, never by hand-written factors.

BMS exports spell units their own way (``°F``, ``CFM``, ``%RH``, ``kBtu/hr``, ``W/m2``). :func:`parse_unit`
rewrites those spellings into pint's (a spelling table, no conversion factors) and :func:`convert` turns an array
of values into the unit a role needs (``degC``, ``m**3/s``, ``kW``, ``kWh``, ``W/m**2``, ``dimensionless``),
refusing a unit of the wrong dimension (a temperature for a flow) with a :class:`UnitError`.
"""

from __future__ import annotations

import functools
import re

import numpy as np
import pint

from bsel.errors import InputError

__all__ = ["UNIT_ALIASES", "UnitError", "convert", "parse_unit", "registry"]


class UnitError(InputError):
    """A unit that pint cannot read, or one of the wrong dimension for the point's role."""


#: BMS spellings (compared lower-case, spaces removed) -> pint expressions. Spellings only: pint does the factors.
#: ``cfm`` must be here: pint reads it as centi-fermi.
UNIT_ALIASES: dict[str, str] = {
    "°f": "degF",
    "degf": "degF",
    "f": "degF",
    "deg_f": "degF",
    "°c": "degC",
    "degc": "degC",
    "c": "degC",
    "deg_c": "degC",
    "k": "kelvin",
    "cfm": "ft**3/min",
    "ft3/min": "ft**3/min",
    "l/s": "L/s",
    "lps": "L/s",
    "m3/s": "m**3/s",
    "m3/h": "m**3/h",
    "%": "percent",
    "%rh": "percent",
    "pct": "percent",
    "percent": "percent",
    "fraction": "dimensionless",
    "-": "dimensionless",
    "0/1": "dimensionless",
    "onoff": "dimensionless",
    "w/m2": "W/m**2",
    "w/m²": "W/m**2",
    "btu/h/ft2": "Btu/h/ft**2",
    "btu/hr/ft2": "Btu/h/ft**2",
    "btu/hr-ft2": "Btu/h/ft**2",
    "kbtu/hr": "kBtu/h",
    "kbtu/h": "kBtu/h",
    "mbh": "kBtu/h",
    "btu/hr": "Btu/h",
    "tons": "ton_of_refrigeration",
    "ton": "ton_of_refrigeration",
    "tr": "ton_of_refrigeration",
    "kw": "kW",
    "w": "W",
    "kwh": "kWh",
    "wh": "Wh",
    "mwh": "MWh",
    "kbtu": "kBtu",
    "mmbtu": "MMBtu",
    "therm": "therm",
    "therms": "therm",
}
_NOT_UNITS = {
    "ccf": "'ccf' is a volume of gas, not an energy: convert it to therms or kBtu with the utility's heat content"
}


@functools.lru_cache(maxsize=1)
def registry() -> pint.UnitRegistry:
    """The one pint registry of bsel (offset units such as degF allowed in arrays)."""
    reg = pint.UnitRegistry(autoconvert_offset_to_baseunit=False)
    reg.define("MMBtu = 1e6 * Btu")
    return reg


def parse_unit(text: str) -> pint.Unit:
    """A BMS unit spelling as a pint unit; :class:`UnitError` if it is not one."""
    key = re.sub(r"\s+", "", str(text)).lower()
    if not key:
        raise UnitError("no unit given")
    if key in _NOT_UNITS:
        raise UnitError(_NOT_UNITS[key])
    expr = UNIT_ALIASES.get(key, str(text).strip())
    try:
        return registry().Unit(expr)
    except (pint.errors.UndefinedUnitError, pint.errors.DefinitionSyntaxError, ValueError, AttributeError) as exc:
        raise UnitError(f"'{text}' is not a unit pint can read ({exc})") from exc


def convert(values: np.ndarray, unit: str, target: str, what: str) -> np.ndarray:
    """``values`` in ``unit`` converted to ``target`` (a pint expression), float64 of the same shape.

    ``what`` names the quantity in the error (e.g. ``"a flow (role airflow)"``).

    Raises
    ------
    UnitError
        If ``unit`` is not readable or not of ``target``'s dimension.
    """
    reg = registry()
    src = parse_unit(unit)
    dst = reg.Unit(target)
    if reg.Quantity(1.0, src).dimensionality != reg.Quantity(1.0, dst).dimensionality:
        raise UnitError(f"'{unit}' is not {what}: expected a unit convertible to {target}")
    return np.asarray(reg.Quantity(np.asarray(values, dtype=np.float64), src).to(dst).magnitude, dtype=np.float64)
