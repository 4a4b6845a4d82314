"""Unit strings (pint-style notation) to SI scale factors and dimensions.

Only multiplicative units occur in damper data, so a unit is a product of powers of known symbols with
optional SI prefixes: ``mm``, ``mm/s``, ``m/s^2``, ``kN``, ``ms``, ``mA``, ``degC``, ``N*s/m``, ``in``,
``lbf``. ``to_si_factor("mm/s") == 1e-3``; ``to_si_factor("mm", "length")`` also checks the dimension.
Temperatures in degC stay in degC (the code's SI choice for temperature, see ARCHITECTURE.md); kelvin
and degF are not accepted. Limits: at most MAX_UNIT_CHARS characters, exponents within +-MAX_EXPONENT.
"""

from __future__ import annotations

import re

MAX_UNIT_CHARS = 64
MAX_EXPONENT = 4

# exponents of (length, mass, time, current, temperature)
Dimension = tuple[int, int, int, int, int]
DIMENSIONS: dict[str, Dimension] = {
    "dimensionless": (0, 0, 0, 0, 0),
    "length": (1, 0, 0, 0, 0),
    "mass": (0, 1, 0, 0, 0),
    "time": (0, 0, 1, 0, 0),
    "current": (0, 0, 0, 1, 0),
    "temperature": (0, 0, 0, 0, 1),
    "velocity": (1, 0, -1, 0, 0),
    "force": (1, 1, -2, 0, 0),
    "voltage": (2, 1, -3, -1, 0),
    "frequency": (0, 0, -1, 0, 0),
    "pressure": (-1, 1, -2, 0, 0),
}
_BASE_NAMES = ("m", "kg", "s", "A", "degC")

# symbol -> (factor to SI, dimension name). Prefixable symbols get SI prefixes.
_BASE: dict[str, tuple[float, str]] = {
    "m": (1.0, "length"),
    "meter": (1.0, "length"),
    "metre": (1.0, "length"),
    "in": (0.0254, "length"),
    "inch": (0.0254, "length"),
    "s": (1.0, "time"),
    "sec": (1.0, "time"),
    "second": (1.0, "time"),
    "min": (60.0, "time"),
    "h": (3600.0, "time"),
    "N": (1.0, "force"),
    "newton": (1.0, "force"),
    "lbf": (4.4482216152605, "force"),
    "kgf": (9.80665, "force"),
    "V": (1.0, "voltage"),
    "volt": (1.0, "voltage"),
    "A": (1.0, "current"),
    "ampere": (1.0, "current"),
    "Hz": (1.0, "frequency"),
    "Pa": (1.0, "pressure"),
    "bar": (1e5, "pressure"),
    "degC": (1.0, "temperature"),
    "°C": (1.0, "temperature"),
    "celsius": (1.0, "temperature"),
    "g": (1e-3, "mass"),
    "1": (1.0, "dimensionless"),
    "": (1.0, "dimensionless"),
}
_PREFIXABLE = {"m", "s", "N", "V", "A", "Hz", "Pa", "g"}
_PREFIX = {"G": 1e9, "M": 1e6, "k": 1e3, "h": 1e2, "c": 1e-2, "m": 1e-3, "u": 1e-6, "µ": 1e-6, "n": 1e-9}
_TOKEN = re.compile(r"\s*([*/]?)\s*([A-Za-zµ°]+|1)\s*(?:(?:\^|\*\*)\s*(-?\d+))?\s*")


class UnitError(ValueError):
    """A unit string that is not understood, or not of the expected dimension."""


def _symbol(symbol: str) -> tuple[float, str]:
    if symbol in _BASE:
        return _BASE[symbol]
    for prefix, scale in _PREFIX.items():
        rest = symbol[len(prefix):]
        if symbol.startswith(prefix) and rest in _PREFIXABLE:
            factor, dimension = _BASE[rest]
            return scale * factor, dimension
    raise UnitError(f"unknown unit symbol '{symbol}'")


def describe(dimension: Dimension) -> str:
    """A dimension's name ('force') or, when it has none, its SI base form ('kg*m^2')."""
    for name, dims in DIMENSIONS.items():
        if dims == dimension:
            return name
    return "*".join(f"{base}^{p}" if p != 1 else base for base, p in zip(_BASE_NAMES, dimension, strict=True) if p)


def parse_unit(unit: str) -> tuple[float, Dimension]:
    """(factor to SI, dimension) of ``unit``; raises UnitError naming the unit when not understood."""
    if not isinstance(unit, str):
        raise UnitError(f"unit must be a string, got {type(unit).__name__} {unit!r}")
    if len(unit) > MAX_UNIT_CHARS:
        raise UnitError(f"unknown unit '{unit[:MAX_UNIT_CHARS]}...': longer than {MAX_UNIT_CHARS} characters")
    text = unit.strip()
    if text in _BASE:
        factor, name = _BASE[text]
        return factor, DIMENSIONS[name]
    pos = 0
    factor = 1.0
    dimension = [0, 0, 0, 0, 0]
    first = True
    while pos < len(text):
        match = _TOKEN.match(text, pos)
        if not match or match.end() == pos:
            raise UnitError(f"unknown unit '{unit}'")
        op, symbol, power = match.group(1), match.group(2), match.group(3)
        if first and op == "/":
            raise UnitError(f"unknown unit '{unit}'")
        exponent = int(power) if power else 1
        if abs(exponent) > MAX_EXPONENT:
            raise UnitError(f"unknown unit '{unit}': exponent {exponent} is beyond +-{MAX_EXPONENT}")
        if op == "/":
            exponent = -exponent
        try:
            scale, name = _symbol(symbol)
        except UnitError as exc:
            raise UnitError(f"unknown unit '{unit}': {exc}") from None
        factor *= scale**exponent
        dimension = [d + exponent * e for d, e in zip(dimension, DIMENSIONS[name], strict=True)]
        pos = match.end()
        first = False
    return factor, (dimension[0], dimension[1], dimension[2], dimension[3], dimension[4])


def to_si_factor(unit: str, expect: str | tuple[str, ...] | None = None) -> float:
    """Factor that converts a value in ``unit`` to SI (``value_si = value * factor``).

    ``expect``: a name of DIMENSIONS (or several) the unit must have. Raises UnitError naming the unit
    when it is not understood or of another dimension.
    """
    factor, dimension = parse_unit(unit)
    if expect is not None:
        allowed = (expect,) if isinstance(expect, str) else expect
        if dimension not in [DIMENSIONS[name] for name in allowed]:
            raise UnitError(f"wrong unit '{unit}': a {describe(dimension)}, expected a {' or '.join(allowed)}")
    return factor
