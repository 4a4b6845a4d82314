"""The checked contents of a dataset manifest (TOML), before any data file is read.

``parse_manifest`` turns the TOML document into a ``ManifestSpec`` or raises ``DataError`` naming the
manifest, the column where the problem is in one, and the rule: every field has the type it needs,
units are known and of the role's dimension, numbers are finite (amplitude and frequency > 0), and
every test file lies inside the manifest's folder (no absolute paths, no ``..`` out of it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from pzdrig.identify.errors import DataError
from pzdrig.identify.units import UnitError, to_si_factor

REQUIRED_ROLES = ("time", "displacement", "force")
OPTIONAL_ROLES = ("velocity", "input", "input_command", "temperature")
INPUT_SOURCES = ("measured", "commanded", "both")  # which per-sample input the fit uses
FORMAT_KINDS = ("text", "csv", "parquet")
INPUT_DIMENSIONS = ("voltage", "current", "dimensionless")
ROLE_DIMENSIONS: dict[str, str | tuple[str, ...]] = {
    "time": "time", "displacement": "length", "velocity": "velocity", "force": "force",
    "temperature": "temperature", "input": INPUT_DIMENSIONS, "input_command": INPUT_DIMENSIONS,
}


@dataclass(frozen=True)
class TestSpec:
    """One ``[[tests]]`` entry: the file as written and resolved, the level (SI) and the condition."""

    __test__ = False  # not a pytest class

    file: str
    path: Path
    level: float | None  # None: the record's per-sample input gives it (its median)
    amplitude_m: float | None
    frequency_hz: float | None


@dataclass(frozen=True)
class ManifestSpec:
    """What a manifest says: the input, the file format, the unit of each role, the tests."""

    input_name: str
    input_unit: str
    kind: str
    columns: list[str]
    role_to_column: dict[str, str]
    units: dict[str, str]  # role -> unit string
    factors: dict[str, float]  # role -> factor to SI
    tests: list[TestSpec]
    input_source: str | None = None  # [input] fit_on: measured (the input column), commanded, both


def _table(doc: dict, key: str, src: str, needs: str) -> dict:
    value = doc.get(key)
    if not isinstance(value, dict):
        raise DataError(src, None, f"manifest needs a [{key}] table with {needs}")
    return value


def _strings(value: object, what: str, src: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) and v.strip() for v in value):
        raise DataError(src, None, f"{what} must be a list of non-empty strings, got {value!r:.80}")
    return value


def _string_map(value: object, what: str, src: str) -> dict[str, str]:
    if not isinstance(value, dict) or not all(isinstance(v, str) for v in value.values()):
        raise DataError(src, None, f"{what} must be a table of strings, got {value!r:.80}")
    return value


def _number(value: object, what: str, src: str, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise DataError(src, None, f"{what} must be a finite number, got {value!r:.80}")
    if positive and value <= 0:
        raise DataError(src, None, f"{what} must be > 0, got {value!r}")
    return float(value)


def _factor(unit: str, role: str, column: str | None, src: str) -> float:
    try:
        return to_si_factor(unit, ROLE_DIMENSIONS[role])
    except UnitError as exc:
        raise DataError(src, column, str(exc)) from None


def _roles(fmt: dict, columns: list[str], src: str) -> dict[str, str]:
    """role -> column; a column is its own role unless [format.roles] maps it to one."""
    mapping = _string_map(fmt.get("roles", {}), "[format.roles]", src)
    roles = {c: c for c in columns}
    for column, role in mapping.items():
        if column not in columns:
            raise DataError(src, column, f"[format.roles] names a column that is not in [format] columns {columns}")
        if role not in REQUIRED_ROLES + OPTIONAL_ROLES:
            raise DataError(src, column, f"[format.roles] role '{role}' is not one of {REQUIRED_ROLES + OPTIONAL_ROLES}")
        roles[column] = role
    role_to_column: dict[str, str] = {}
    for column, role in roles.items():
        if role not in REQUIRED_ROLES + OPTIONAL_ROLES:
            continue  # a column the reader skips
        if role in role_to_column:
            raise DataError(src, column, f"columns '{role_to_column[role]}' and '{column}' are both the '{role}'")
        role_to_column[role] = column
    for role in REQUIRED_ROLES:
        if role not in role_to_column:
            raise DataError(src, role, f"missing column: [format] columns {columns} name no '{role}'")
    return role_to_column


def _test(index: int, entry: object, folder: Path, input_factor: float, src: str,
          per_sample_input: bool = False) -> TestSpec:
    where = f"[[tests]] entry {index}"
    if not isinstance(entry, dict):
        raise DataError(src, None, f"{where} must be a table with 'file' and 'input'")
    if "file" not in entry or ("input" not in entry and not per_sample_input):
        raise DataError(src, None, f"{where} needs 'file' and 'input' (or an input column in [format] columns)")
    file = entry["file"]
    if not isinstance(file, str) or not file.strip() or "\x00" in file:
        raise DataError(src, None, f"{where}: 'file' must be a file name, got {file!r:.80}")
    if Path(file).is_absolute():
        raise DataError(src, None, f"{where}: file '{file}' is an absolute path; give it relative to the manifest")
    path = (folder / file).resolve()
    if not path.is_relative_to(folder.resolve()):
        raise DataError(src, None, f"{where}: file '{file}' lies outside the manifest's folder {folder}")
    level = _number(entry["input"], f"{where}: 'input'", src) * input_factor if "input" in entry else None
    amplitude = entry.get("amplitude_mm")
    frequency = entry.get("frequency_hz")
    return TestSpec(
        file=file, path=path, level=level,
        amplitude_m=None if amplitude is None else _number(amplitude, f"{where}: 'amplitude_mm'", src, True) * 1e-3,
        frequency_hz=None if frequency is None else _number(frequency, f"{where}: 'frequency_hz'", src, True))


def parse_manifest(doc: dict, manifest: Path) -> ManifestSpec:
    """Check a parsed manifest document; paths are taken relative to ``manifest``'s folder."""
    src = str(manifest)
    input_spec = _table(doc, "input", src, "'name' and 'unit'")
    input_unit = input_spec.get("unit")
    input_name = input_spec.get("name", "input")
    if not isinstance(input_unit, str) or not isinstance(input_name, str):
        raise DataError(src, None, "[input] 'name' and 'unit' must be strings")
    input_factor = _factor(input_unit, "input", "input", src)
    fmt = _table(doc, "format", src, "'kind', 'columns' and 'units'")
    kind = fmt.get("kind", "text")
    if kind not in FORMAT_KINDS:
        raise DataError(src, None, f"[format] kind {kind!r:.40} is not one of {FORMAT_KINDS}")
    columns = _strings(fmt.get("columns", []), "[format] columns", src)
    if len(set(columns)) != len(columns):
        twice = next(c for c in columns if columns.count(c) > 1)
        raise DataError(src, twice, f"[format] columns name '{twice}' more than once")
    units_by_column = _string_map(fmt.get("units", {}), "[format] units", src)
    role_to_column = _roles(fmt, columns, src)
    units: dict[str, str] = {}
    for role, column in role_to_column.items():
        if role in ("input", "input_command"):
            units[role] = units_by_column.get(column, input_unit)
        elif column not in units_by_column:
            raise DataError(src, column, "no unit given in [format] units")
        else:
            units[role] = units_by_column[column]
    factors = {role: _factor(unit, role, role_to_column[role], src) for role, unit in units.items()}
    entries = doc.get("tests", [])
    if not isinstance(entries, list):
        raise DataError(src, None, "[[tests]] must be an array of tables")
    if not entries:
        raise DataError(src, None, "empty manifest: no [[tests]] entries")
    per_sample = "input" in role_to_column or "input_command" in role_to_column
    tests = [_test(i, entry, manifest.parent, input_factor, src, per_sample) for i, entry in enumerate(entries)]
    fit_on = input_spec.get("fit_on")
    if fit_on is not None and fit_on not in INPUT_SOURCES:
        raise DataError(src, None, f"[input] fit_on {fit_on!r:.40} is not one of {INPUT_SOURCES}")
    return ManifestSpec(input_name=input_name, input_unit=input_unit, kind=kind, columns=columns,
                        role_to_column=role_to_column, units=units, factors=factors, tests=tests,
                        input_source=fit_on)
