"""Property tests of the data readers (issue 10, 3b).

Any manifest, data file or run directory a user could bring (truncated, wrong units, NaN, duplicate or
non-rising time, empty, binary, huge, missing columns, wrong types, corrupt run.json or Parquet
segment, TOML syntax errors, files outside the manifest's folder) gives either a Dataset whose
invariants hold (finite float64 values, strictly rising time, SI units) or a ``DataError`` whose
``source`` names the file and, where the problem is in one column, whose ``column`` names it. Any other
exception fails the test.

Deterministic by default (derandomized, fixed example counts). More examples with random seeds:
``PZDRIG_READER_EXAMPLES=2000 pytest tests/identify/test_reader_properties.py``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from id_synth import write_run

from identify import tables
from identify.dataset import Dataset, load_manifest, load_run, load_sources
from identify.errors import DataError
from identify.quality import MIN_SAMPLES
from identify.units import DIMENSIONS, parse_unit

REPO = Path(__file__).resolve().parents[2]
MR_DAMPER_DIR = REPO.parent / "shared" / "datasets" / "utfsm-mr-damper"
SIM_RUN = REPO / "sample_logs" / "characterisation-sim"


def reader_settings(examples: int) -> settings:
    """``examples`` derandomized examples (CI); PZDRIG_READER_EXAMPLES=N gives N random ones."""
    extra = os.environ.get("PZDRIG_READER_EXAMPLES")
    return settings(max_examples=int(extra) if extra else examples, derandomize=not extra, deadline=None,
                    database=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


ROLES = ("time", "displacement", "velocity", "force")
KINDS = ("text", "csv", "parquet")
UNITS = {"time": [("s", 1.0), ("ms", 1e-3)],
         "displacement": [("m", 1.0), ("mm", 1e-3), ("cm", 1e-2), ("in", 0.0254)],
         "velocity": [("m/s", 1.0), ("mm/s", 1e-3), ("in/s", 0.0254)],
         "force": [("N", 1.0), ("kN", 1e3), ("lbf", 4.4482216152605)]}
ROLE_DIMENSION = {"time": "time", "displacement": "length", "velocity": "velocity", "force": "force"}
WRONG_UNITS = {"time": ["m", "N", "Hz", "mm/s"], "displacement": ["s", "N", "mm/s", "m^2"],
               "velocity": ["m", "s", "m/s^2", "N*s/m"], "force": ["kg", "N*m", "Pa", "V"]}
UNKNOWN_UNITS = ["furlong", "xyz", "mm/", "/s", "kmm", "m^99", "N**-7", "m s s s s s s s s s s s s s s s s s s s s s s s"
                 "s s s s s s s s s s s s s s s s", "mm\x00"]
BAD_CELLS = ["abc", "--", "0x1F", "1e", "true", "1.2.3", "N/A?"]
HUGE = [1e308, -1e308, 1.7976931348623157e308, 1e300]


@dataclass
class Record:
    """A valid test in SI plus the units it is written in."""

    si: dict[str, np.ndarray]
    units: dict[str, tuple[str, float]]
    level: float

    @property
    def roles(self) -> list[str]:
        return list(self.si)

    def in_file_units(self) -> dict[str, np.ndarray]:
        return {role: self.si[role] / self.units[role][1] for role in self.si}


@st.composite
def records(draw, velocity: bool | None = None) -> Record:
    n = draw(st.integers(MIN_SAMPLES, 160))
    dt = draw(st.sampled_from([1e-3, 2e-3, 5e-3]))
    cycles = draw(st.floats(1.0, 5.0))
    amplitude = draw(st.floats(1e-3, 0.05))
    t0 = draw(st.sampled_from([0.0, 12.5]))
    t = t0 + np.arange(n) * dt
    w = 2 * np.pi * cycles / (n * dt)
    si = {"time": t, "displacement": amplitude * np.sin(w * (t - t0))}
    if velocity if velocity is not None else draw(st.booleans()):
        si["velocity"] = amplitude * w * np.cos(w * (t - t0))
    si["force"] = 2000.0 * amplitude * w * np.cos(w * (t - t0)) + 5.0
    units = {role: draw(st.sampled_from(UNITS[role])) for role in si}
    return Record(si=si, units=units, level=draw(st.sampled_from([0.0, 0.5, 150.0])))


# --- writing what a user brings -------------------------------------------------------------------------------

def toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(value)


def toml_text(doc: dict) -> str:
    """A manifest as a user writes it: scalars, then [tables], then [[tests]] sections."""
    def is_tables(value: object) -> bool:
        return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)

    lines = [f"{k} = {toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict) and not is_tables(v)]
    for key, value in doc.items():
        if isinstance(value, dict):
            lines += ["", f"[{key}]"] + [f"{json.dumps(k)} = {toml_value(v)}" for k, v in value.items()]
    for key, value in doc.items():
        if is_tables(value):
            for entry in value:
                lines += ["", f"[[{key}]]"] + [f"{json.dumps(k)} = {toml_value(v)}" for k, v in entry.items()]
    return "\n".join(lines) + "\n"


def manifest_doc(rec: Record, kind: str, file: str) -> dict:
    return {"name": "property test",
            "input": {"name": "voltage", "unit": "V"},
            "format": {"kind": kind, "columns": rec.roles, "units": {r: rec.units[r][0] for r in rec.roles}},
            "tests": [{"file": file, "input": rec.level, "amplitude_mm": 10.0, "frequency_hz": 1.0}]}


def cells(rec: Record) -> list[list[str]]:
    values = rec.in_file_units()
    return [[repr(float(values[r][i])) for r in rec.roles] for i in range(len(rec.si["time"]))]


def write_text_table(path: Path, rows: list[list[str]], header: list[str] | None, kind: str) -> None:
    sep = "," if kind == "csv" else " "
    lines = ([sep.join(header)] if header is not None else []) + [sep.join(r) for r in rows]
    path.write_text("\n".join(lines) + ("\n" if lines else ""))


def write_data(path: Path, rec: Record, kind: str) -> None:
    if kind == "parquet":
        pd.DataFrame(rec.in_file_units()).to_parquet(path)
    else:
        write_text_table(path, cells(rec), rec.roles if kind == "csv" else None, kind)


def mutate_bytes(path: Path, op: tuple) -> None:
    raw = path.read_bytes()
    name = op[0]
    if name == "truncate":
        raw = raw[: int(op[1] * len(raw))]
    elif name == "overwrite":
        at = int(op[1] * len(raw))
        raw = raw[:at] + op[2] + raw[at + len(op[2]):]
    elif name == "insert":
        at = int(op[1] * len(raw))
        raw = raw[:at] + op[2] + raw[at:]
    elif name == "garbage":
        raw = op[1]
    elif name == "empty":
        raw = b""
    path.write_bytes(raw)


BYTE_OPS = st.one_of(
    st.tuples(st.just("truncate"), st.floats(0.0, 1.0)),
    st.tuples(st.just("overwrite"), st.floats(0.0, 1.0), st.binary(min_size=1, max_size=16)),
    st.tuples(st.just("insert"), st.floats(0.0, 1.0), st.binary(min_size=1, max_size=16)),
    st.tuples(st.just("garbage"), st.binary(max_size=300)),
    st.tuples(st.just("empty")))


# --- checking the outcome -------------------------------------------------------------------------------------

def outcome(load) -> Dataset | DataError:
    """The reader's result or its DataError; any other exception propagates and fails the test."""
    try:
        return load()
    except DataError as err:
        return err


def assert_invariants(data: Dataset) -> None:
    assert isinstance(data, Dataset) and data.tests
    for rec in data.tests:
        n = len(rec.time_s)
        assert n >= MIN_SAMPLES
        for values in (rec.time_s, rec.displacement_m, rec.velocity_m_s, rec.force_n, rec.input_u,
                       rec.damper_temperature_c):
            if values is not None:
                assert values.dtype == np.float64 and values.shape == (n,)
                assert np.all(np.isfinite(values))
        assert np.all(np.diff(rec.time_s) > 0)


def assert_error(err: DataError, sources: set[str], column: str | None = None) -> None:
    assert isinstance(err, DataError)
    assert err.source in sources, f"{err} names {err.source!r}, expected one of {sources}"
    assert err.problem and "\n" not in str(err)  # one line: the CLI prints it as `error: ...`
    if column is not None:
        assert err.column == column, f"{err} names column {err.column!r}, expected {column!r}"


def assert_si(data: Dataset, expected: dict[str, np.ndarray], rows: slice = slice(None)) -> None:
    """The reader's arrays equal the SI values the file was written from (``rows`` of them)."""
    rec = data.tests[0]
    got = {"time": rec.time_s, "displacement": rec.displacement_m, "velocity": rec.velocity_m_s,
           "force": rec.force_n}
    for role, values in expected.items():
        np.testing.assert_allclose(got[role][rows], values[rows], rtol=1e-12, atol=0, err_msg=role)
    if "velocity" not in expected:
        assert rec.velocity_m_s is None


# --- data files of a manifest ---------------------------------------------------------------------------------

@given(rec=records(), kind=st.sampled_from(["text", "csv", "parquet"]))
@reader_settings(30)
def test_valid_files_read_in_si(rec, kind):
    """Untouched files in any supported units: the Dataset holds the written values in SI."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        write_data(folder / "test.dat", rec, kind)
        (folder / "manifest.toml").write_text(toml_text(manifest_doc(rec, kind, "test.dat")))
        data = load_sources([folder / "manifest.toml"])
        assert_invariants(data)
        assert_si(data, rec.si)
        assert data.tests[0].level == rec.level and np.all(data.tests[0].input_u == rec.level)
        assert data.tests[0].source == str((folder / "test.dat").resolve())


CELL_OPS = ("nan", "bad_cell", "huge", "dup_time", "back_time", "drop_column", "few_rows", "header_line")


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("op", CELL_OPS)
@given(rec=records(), data=st.data())
@reader_settings(6)
def test_cell_level_faults_name_file_and_column(rec, kind, op, data):
    """NaN/inf, non-numeric cells, huge values, duplicate or falling time, a missing column, too few rows,
    a header line in a headerless text file: DataError naming the file and the column, or (huge values
    that still fit in SI) a valid Dataset holding them."""
    n = len(rec.si["time"])
    role = data.draw(st.sampled_from(rec.roles), label="column")
    row = data.draw(st.integers(0, n - 2), label="row")
    values = {r: v.copy() for r, v in rec.in_file_units().items()}
    text: dict[tuple[int, str], str] = {}  # cells written as text instead of a number
    columns = rec.roles
    expect_column: str | None = role
    if op == "nan":
        text[(row, role)] = data.draw(st.sampled_from(["nan", "inf", "-inf", "NaN"]))
    elif op == "bad_cell":
        text[(row, role)] = data.draw(st.sampled_from(BAD_CELLS))
    elif op == "huge":
        values[role][row] = data.draw(st.sampled_from(HUGE))
    elif op in ("dup_time", "back_time"):
        expect_column = "time"
        for r in values:
            if op == "dup_time":
                values[r][row + 1] = values[r][row]
            else:
                values[r][[row, row + 1]] = values[r][[row + 1, row]]
    elif op == "drop_column":
        columns = [r for r in rec.roles if r != role]
        expect_column = role if kind != "text" else rec.roles[-1]  # text: positional, the last one is missing
    elif op == "few_rows":
        keep = data.draw(st.integers(0, MIN_SAMPLES - 1))
        values = {r: v[:keep] for r, v in values.items()}
        expect_column = None if kind == "text" and keep == 0 else "time"
    elif op == "header_line" and kind == "text":
        expect_column = rec.roles[0]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = folder / "test.dat"
        if kind == "parquet":
            frame = pd.DataFrame({r: values[r] for r in columns})
            for (i, r), cell in text.items():
                frame[r] = frame[r].astype(object)
                frame.loc[i, r] = cell
                frame[r] = frame[r].astype(str)
            frame.to_parquet(path)
        else:
            m = len(values["time"])
            rows = [[text.get((i, r), repr(float(values[r][i]))) for r in columns] for i in range(m)]
            header = columns if kind == "csv" or op == "header_line" else None
            write_text_table(path, rows, header, kind)
        (folder / "manifest.toml").write_text(toml_text(manifest_doc(rec, kind, "test.dat")))
        result = outcome(lambda: load_sources([folder / "manifest.toml"]))
        if isinstance(result, DataError):
            assert op not in ("header_line",) or kind == "text", result  # csv header, parquet: valid
            assert_error(result, {str(path.resolve())}, expect_column)
        else:
            assert op in ("huge", "header_line"), f"{op} on {role} gave a valid Dataset"
            assert_invariants(result)
            assert_si(result, {r: values[r] * rec.units[r][1] for r in rec.roles})


PARQUET_TYPES = ("numeric_strings", "text", "bool", "datetime", "lists", "complex_text")


@pytest.mark.parametrize("how", PARQUET_TYPES)
@given(rec=records(), data=st.data())
@reader_settings(6)
def test_parquet_column_of_the_wrong_type(rec, how, data):
    """A Parquet column of text, bools, dates, lists or complex numbers: DataError naming it; numbers stored
    as strings are read as the numbers."""
    role = data.draw(st.sampled_from(rec.roles), label="column")
    frame = pd.DataFrame(rec.in_file_units())
    n = len(frame)
    frame[role] = {"numeric_strings": lambda: frame[role].map(repr),
                   "text": lambda: pd.Series(["x"] * n),
                   "bool": lambda: frame[role] > 0,
                   "datetime": lambda: pd.Timestamp("2026-01-01") + pd.to_timedelta(np.arange(n), unit="ms"),
                   "lists": lambda: pd.Series([[float(v)] for v in frame[role]]),
                   "complex_text": lambda: frame[role].map(lambda v: repr(complex(v, 1.0)))}[how]()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        frame.to_parquet(folder / "test.parquet")
        (folder / "manifest.toml").write_text(toml_text(manifest_doc(rec, "parquet", "test.parquet")))
        result = outcome(lambda: load_manifest(folder / "manifest.toml"))
        if how == "numeric_strings":
            assert_invariants(result)
            assert_si(result, rec.si)
        else:
            assert_error(result, {str((folder / "test.parquet").resolve())}, role)


@given(rec=records(), kind=st.sampled_from(["text", "csv", "parquet"]), op=BYTE_OPS)
@reader_settings(100)
def test_truncated_or_garbled_data_file(rec, kind, op):
    """A data file cut at any byte, with bytes overwritten or inserted, replaced by binary garbage, or
    empty: DataError naming the file, or a Dataset whose invariants hold (e.g. cut at a line end)."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = folder / "test.dat"
        write_data(path, rec, kind)
        mutate_bytes(path, op)
        (folder / "manifest.toml").write_text(toml_text(manifest_doc(rec, kind, "test.dat")))
        result = outcome(lambda: load_sources([folder / "manifest.toml"]))
        if isinstance(result, DataError):
            assert_error(result, {str(path.resolve())})
        else:
            assert_invariants(result)
            if op[0] == "truncate" and kind != "parquet":  # all rows but the cut last one are as written
                n = len(result.tests[0].time_s)
                assert_si(result, {r: v[:n] for r, v in rec.si.items()}, slice(0, n - 1))


# --- the manifest itself --------------------------------------------------------------------------------------

MANIFEST_FIELDS = [
    (("input",), ["V", 3, []]),
    (("input", "unit"), [3, True, ["V"], "N", "m/s", "furlong", None]),
    (("input", "name"), [3, None]),
    (("format",), ["text", 1]),
    (("format", "kind"), ["xlsx", 3, "", None]),
    (("format", "columns"), ["time", [1, 2], [], ["time", "time", "displacement", "force"],
                             ["time", "force"], ["time", "displacement", "force", ""]]),
    (("format", "units"), [["s"], "mm", {"time": 3}, {}]),
    (("format", "roles"), [{"time": "forc"}, {"nosuch": "time"}, {"force": "time"}, ["time"]]),
    (("tests",), [3, [], [3], ["a"], "x.txt"]),
    (("tests", 0, "input"), ["abc", math.nan, math.inf, [1], {"a": 1}, True, None]),
    (("tests", 0, "amplitude_mm"), [-1.0, 0, "x", math.nan, -math.inf]),
    (("tests", 0, "frequency_hz"), [0.0, -3, "1 Hz", math.inf, [1.0]]),
    (("tests", 0, "file"), ["missing.txt", "../outside.txt", "/etc/hostname", "", ".", "sub/../../x.txt", 3,
                            "a\x00b", "x" * 5000, None]),
]


def set_field(doc: dict, path: tuple, value: object) -> None:
    """Set (or, for None, delete) a field of the manifest document."""
    target = doc
    for key in path[:-1]:
        target = target[key]
    if value is None:
        del target[path[-1]]
    else:
        target[path[-1]] = value


@pytest.mark.parametrize("path, value", [(path, value) for path, values in MANIFEST_FIELDS for value in values],
                         ids=lambda v: repr(v)[:30])
@given(rec=records(), kind=st.sampled_from(KINDS))
@reader_settings(3)
def test_manifest_fields_of_the_wrong_kind(rec, kind, path, value):
    """Wrong types, missing keys, non-finite or non-positive numbers, unknown kinds, duplicate or missing
    columns, test files missing, absolute or outside the manifest's folder: DataError naming the manifest
    (or, for a file that is not there, that file)."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "data"
        folder.mkdir()
        (Path(tmp) / "outside.txt").write_text("0 0 0 0\n" * 30)
        write_data(folder / "test.dat", rec, kind)
        doc = manifest_doc(rec, kind, "test.dat")
        set_field(doc, path, value)
        manifest = folder / "manifest.toml"
        manifest.write_text(toml_text(doc))
        result = outcome(lambda: load_manifest(manifest))
        sources = {str(manifest)}
        if path[-1] == "file" and value in ("missing.txt", ".", "x" * 5000):
            sources.add(str((folder / value).resolve()))  # inside the folder, but not a data file there
        if path == ("format", "kind") and value is None:  # read as the default, text: the file fails
            sources.add(str((folder / "test.dat").resolve()))
        harmless = [(("input", "name"), None)] + ([(("format", "kind"), None)] if kind == "text" else [])
        if (path, value) in harmless:  # a missing optional field: its default
            assert_invariants(result)
            assert_si(result, rec.si)
        else:
            assert_error(result, sources)


@given(rec=records(), role=st.sampled_from(ROLES), wrong=st.booleans(), data=st.data())
@reader_settings(30)
def test_unknown_or_wrong_dimension_unit_names_the_column(rec, role, wrong, data):
    """A unit that is unknown, or known but of another dimension (a force in 's'), or absurd (m^99):
    DataError naming the manifest and the column."""
    role = role if role in rec.roles else "force"
    unit = data.draw(st.sampled_from(WRONG_UNITS[role] if wrong else UNKNOWN_UNITS), label="unit")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        write_data(folder / "test.txt", rec, "text")
        doc = manifest_doc(rec, "text", "test.txt")
        doc["format"]["units"][role] = unit
        (folder / "manifest.toml").write_text(toml_text(doc))
        assert_error(outcome(lambda: load_manifest(folder / "manifest.toml")), {str(folder / "manifest.toml")}, role)


@given(rec=records(), role=st.sampled_from(ROLES), unit=st.text(max_size=10))
@reader_settings(40)
def test_any_unit_string(rec, role, unit):
    """Any unit text: DataError naming the column, or read with the unit's factor to SI when the text is a
    unit of the column's dimension."""
    role = role if role in rec.roles else "force"
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        write_data(folder / "test.txt", rec, "text")
        doc = manifest_doc(rec, "text", "test.txt")
        doc["format"]["units"][role] = unit
        (folder / "manifest.toml").write_text(toml_text(doc))
        result = outcome(lambda: load_manifest(folder / "manifest.toml"))
        if isinstance(result, DataError):
            # a text TOML cannot hold (control characters, lone surrogates) fails as TOML, with no column
            assert_error(result, {str(folder / "manifest.toml")}, role if "not valid TOML" not in result.problem
                         and "UTF-8" not in result.problem else None)
        else:
            factor, dimension = parse_unit(unit)
            assert dimension == DIMENSIONS[ROLE_DIMENSION[role]], f"'{unit}' accepted for {role}"
            values = rec.in_file_units()[role] * factor
            assert_invariants(result)
            np.testing.assert_allclose(getattr(result.tests[0], {"time": "time_s", "displacement": "displacement_m",
                                                                 "velocity": "velocity_m_s", "force": "force_n"}[role]),
                                       values, rtol=1e-12)


@given(rec=records(), op=st.one_of(BYTE_OPS, st.tuples(st.just("cut_text"), st.floats(0.0, 1.0))))
@reader_settings(80)
def test_manifest_truncated_garbled_or_binary(rec, op):
    """A manifest cut at any byte or character, garbled, binary or empty: DataError naming the manifest
    (or, when the damaged text still parses, the data file), or a Dataset whose invariants hold."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        write_data(folder / "test.txt", rec, "text")
        manifest = folder / "manifest.toml"
        text = toml_text(manifest_doc(rec, "text", "test.txt"))
        if op[0] == "cut_text":
            manifest.write_text(text[: int(op[1] * len(text))])
        else:
            manifest.write_text(text)
            mutate_bytes(manifest, op)
        result = outcome(lambda: load_sources([manifest]))
        if isinstance(result, DataError):
            assert_error(result, {str(manifest), str((folder / "test.txt").resolve())})
        else:
            assert_invariants(result)


# --- pzdrig run directories -----------------------------------------------------------------------------------

def run_tests(draw) -> list[tuple]:
    """Two steps in write_run's tuple form (name, t, x, v, F, u, amplitude_m, frequency_hz)."""
    out = []
    for index in range(2):
        rec = draw(records(velocity=True))
        t = rec.si["time"] - rec.si["time"][0]
        out.append((f"step{index}", t, rec.si["displacement"], rec.si["velocity"], rec.si["force"],
                    np.full(len(t), rec.level), 0.01, 1.0))
    return out


RUN_JSON_FIELDS = [
    ((), [[], None, 3, "x"]),
    (("start",), [3, "x"]),
    (("steps",), [3, "x", [3], [None]]),
    (("steps", 0, "index"), ["a", 1.5, None, True, 1]),  # 1: the same index as step 1
    (("steps", 0, "voltage_v"), ["x", math.inf, None, [1], 10**400]),
    (("steps", 0, "amplitude_mm"), [-1.0, 0, "x", math.nan]),
    (("steps", 0, "frequency_hz"), [0.0, math.inf, {"a": 1}]),
    (("steps", 0, "voltage_commands"), ["abc", 3, [1], [{"time_s": "x", "voltage_v": 1}],
                                        [{"time_s": 0, "voltage_v": 10**400}], [{"voltage_v": 1}],
                                        [{"time_s": 5, "voltage_v": 1}, {"time_s": 1, "voltage_v": 2}]]),
]
SEGMENT_OPS = ("drop", "nan", "text", "bool", "numeric_strings", "fraction_step", "time_back", "no_rows")


SEGMENT_COLUMNS = ("time_s", "displacement_m", "velocity_m_s", "force_n", "voltage_v", "damper_temperature_c", "step")
RUN_FAULTS = ([("json_field", path, value) for path, values in RUN_JSON_FIELDS for value in values]
              + [("segment", op, column) for op in SEGMENT_OPS for column in SEGMENT_COLUMNS]
              + [("json_missing",), ("no_segments",)])


def set_json(doc: object, path: tuple, value: object) -> object:
    if not path:
        return value
    target = doc
    for key in path[:-1]:
        target = target[key]
    if value is None:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return doc


def mutate_segment(seg: Path, op: str, column: str, pick: int) -> str | None:
    """Damage one segment; the column the error must name (None: not tied to this segment's column)."""
    frame = pd.read_parquet(seg).reset_index(drop=True)  # write_run keeps the run's row labels
    n = len(frame)
    row = pick % n
    if op == "drop":
        frame = frame.drop(columns=[column])
    elif op == "nan":
        frame[column] = frame[column].astype(float)
        frame.loc[row, column] = np.nan
    elif op == "text":
        frame[column] = frame[column].astype(str)
        frame.loc[row, column] = "abc"
    elif op == "bool":
        frame[column] = frame[column] > frame[column].median()
    elif op == "numeric_strings":
        frame[column] = frame[column].map(repr)
    elif op == "fraction_step":
        frame["step"] = frame["step"].astype(float)
        frame.loc[row, "step"] += 0.5
        column = "step"
    elif op == "time_back":
        frame.loc[row, "time_s"] -= 1.0
        column = "time"  # judged on the step's samples, not on one segment
    elif op == "no_rows":
        frame = frame.iloc[:0]
    pq.write_table(pa.Table.from_pandas(frame, preserve_index=False), seg)
    return column


def check_run_fault(data: st.DataObject, fault: tuple) -> None:
    """Write a two-step run, apply ``fault``, read it: DataError naming run.json or the segment (and the
    column), or a Dataset whose invariants hold (only for the faults listed as harmless)."""
    tests = run_tests(data.draw)
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = write_run(Path(tmp), tests, segment_rows=data.draw(st.sampled_from([50, 120, 1000])))
        run_json = run_dir / "run.json"
        segments = sorted((run_dir / "samples").glob("segment-*.parquet"))
        seg = segments[data.draw(st.integers(0, len(segments) - 1), label="segment")]
        sources: set[str] = {str(run_json)}
        column = None
        kind = fault[0]
        if kind == "json_field":
            doc = json.loads(run_json.read_text())
            if fault[1] == ("steps", 0, "index") and fault[2] == 1:
                doc["steps"][0]["index"] = 1
            else:
                doc = set_json(doc, fault[1], fault[2])
            run_json.write_text(json.dumps(doc))
        elif kind == "json_bytes":
            mutate_bytes(run_json, data.draw(BYTE_OPS, label="bytes"))
        elif kind == "json_missing":
            run_json.unlink()
        elif kind == "segment_bytes":
            mutate_bytes(seg, data.draw(BYTE_OPS, label="bytes"))
            sources = {str(seg), str(run_dir / "samples")} | {f"{run_dir}/samples (step {i})" for i in range(2)}
        elif kind == "segment":
            _, op, col = fault
            column = mutate_segment(seg, op, col, data.draw(st.integers(0, 10**6), label="row"))
            sources = {str(seg), str(run_dir / "samples")} | {f"{run_dir}/samples (step {i})" for i in range(2)}
            if op in ("no_rows", "time_back"):
                column = None if op == "no_rows" else column
            elif op == "drop" and col not in ("time_s", "displacement_m", "force_n", "step"):
                column = None  # an optional column: readable without it
        else:
            shutil.rmtree(run_dir / "samples")
            (run_dir / "samples").mkdir()
            sources = {str(run_dir / "samples")}
        result = outcome(lambda: load_sources([run_dir]) if run_json.exists() else load_run(run_dir))
        if isinstance(result, DataError):
            assert_error(result, sources, column)
            assert str(run_dir) in result.source
        else:
            assert kind not in ("json_missing", "no_segments"), "a broken run read as valid"
            if kind == "json_field":
                assert fault[1:] == (("steps", 0, "voltage_v"), None), f"{fault} read as valid"
            if kind == "segment":
                optional = fault[2] in ("velocity_m_s", "voltage_v", "damper_temperature_c")
                assert fault[1] in ("numeric_strings", "no_rows", "time_back") or (
                    fault[1] == "drop" and optional), f"{fault} read as valid"
            assert_invariants(result)
            if kind == "segment" and fault[1] == "numeric_strings":
                for rec, original in zip(result.tests, tests, strict=True):
                    np.testing.assert_allclose(rec.force_n, original[4], rtol=1e-12)


@pytest.mark.parametrize("fault", RUN_FAULTS, ids=lambda v: repr(v)[:40])
@given(data=st.data())
@reader_settings(2)
def test_run_directory_faults(data, fault):
    """run.json missing, not an object, or with fields of the wrong kind; a segment lacking a column,
    holding NaN, text, bools or fractional steps, with no rows or falling time; no segments."""
    check_run_fault(data, fault)


@pytest.mark.parametrize("fault", [("json_bytes",), ("segment_bytes",)])
@given(data=st.data())
@reader_settings(40)
def test_run_directory_cut_or_garbled(data, fault):
    """run.json or one segment cut at any byte, garbled, binary or empty."""
    check_run_fault(data, fault)


@pytest.mark.skipif(not (SIM_RUN / "run.json").is_file(), reason=f"{SIM_RUN} is absent")
@given(op=BYTE_OPS, pick=st.integers(0, 10**6), target=st.sampled_from(["segment", "run.json"]))
@reader_settings(12)
def test_damaged_copy_of_the_recorded_sample_run(op, pick, target):
    """The simulated rig's recorded run (sample_logs) with one segment or its run.json damaged."""
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / SIM_RUN.name
        shutil.copytree(SIM_RUN, run_dir, ignore=shutil.ignore_patterns("*.blf", "*.csv"))
        segments = sorted((run_dir / "samples").glob("segment-*.parquet"))
        path = segments[pick % len(segments)] if target == "segment" else run_dir / "run.json"
        mutate_bytes(path, op)
        result = outcome(lambda: load_run(run_dir))
        if isinstance(result, DataError):
            steps = {f"{run_dir}/samples (step {i})" for i in range(8)}
            assert_error(result, {str(path)} | steps if target == "segment" else {str(path)})
        else:
            assert_invariants(result)


@pytest.mark.skipif(not (MR_DAMPER_DIR / "manifest.toml").is_file(),
                    reason=f"real MR-damper data not available: {MR_DAMPER_DIR} is absent (../shared)")
@given(op=BYTE_OPS)
@reader_settings(12)
def test_damaged_copy_of_a_real_mr_damper_file(op):
    """A real UTFSM test file (text, 4 columns) damaged like a bad copy or download."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        name = "25mm0x25Hz0A.txt"
        shutil.copy(MR_DAMPER_DIR / name, folder / name)
        text = (MR_DAMPER_DIR / "manifest.toml").read_text()
        header = text[: text.index("[[tests]]")]
        (folder / "manifest.toml").write_text(header + f'[[tests]]\nfile = "{name}"\ninput = 0.0\n')
        mutate_bytes(folder / name, op)
        result = outcome(lambda: load_manifest(folder / "manifest.toml"))
        if isinstance(result, DataError):
            assert_error(result, {str((folder / name).resolve())})
        else:
            assert_invariants(result)


# --- huge files: refused on their size, never loaded ----------------------------------------------------------

def sparse(path: Path, size: int) -> None:
    with open(path, "wb") as handle:
        handle.truncate(size)


@pytest.mark.parametrize("kind", ["text", "csv", "parquet"])
def test_data_file_above_the_byte_limit_is_refused_unread(tmp_path, kind):
    rec = Record(si={"time": np.arange(30.0), "displacement": np.sin(np.arange(30.0)),
                     "force": np.cos(np.arange(30.0))}, units={r: ("s" if r == "time" else "m" if r == "displacement"
                                                                   else "N", 1.0) for r in ROLES}, level=0.0)
    sparse(tmp_path / "huge.dat", tables.MAX_FILE_BYTES + 1)
    (tmp_path / "manifest.toml").write_text(toml_text(manifest_doc(rec, kind, "huge.dat")))
    err = outcome(lambda: load_manifest(tmp_path / "manifest.toml"))
    assert_error(err, {str(tmp_path / "huge.dat")})
    assert f"above the limit of {tables.MAX_FILE_BYTES} bytes" in err.problem


def test_manifest_and_run_json_above_the_byte_limit_are_refused(tmp_path):
    sparse(tmp_path / "manifest.toml", tables.MAX_DOC_BYTES + 1)
    err = outcome(lambda: load_sources([tmp_path / "manifest.toml"]))
    assert_error(err, {str(tmp_path / "manifest.toml")})
    assert "above the limit" in err.problem
    run_dir = tmp_path / "run"
    (run_dir / "samples").mkdir(parents=True)
    sparse(run_dir / "run.json", tables.MAX_DOC_BYTES + 1)
    err = outcome(lambda: load_sources([run_dir]))
    assert_error(err, {str(run_dir / "run.json")})
    assert "above the limit" in err.problem


def test_segment_above_the_byte_limit_is_refused(tmp_path):
    t = np.arange(40) * 1e-3
    run_dir = write_run(tmp_path, [("s", t, np.sin(40 * t), np.cos(40 * t), np.cos(40 * t), np.zeros(40), 0.01, 1.0)])
    seg = sorted((run_dir / "samples").glob("*.parquet"))[0]
    sparse(seg, tables.MAX_FILE_BYTES + 1)
    assert_error(outcome(lambda: load_run(run_dir)), {str(seg)})


def test_parquet_above_the_row_limit_is_refused_from_its_metadata(tmp_path):
    """MAX_ROWS + 1 rows (a few MB as Parquet): refused from the footer, before the columns are read."""
    rows = tables.MAX_ROWS + 1
    pq.write_table(pa.table({"time": pa.array(np.zeros(rows, np.int8))}), tmp_path / "long.parquet")
    rec = Record(si={"time": np.zeros(1), "displacement": np.zeros(1), "force": np.zeros(1)},
                 units={"time": ("s", 1.0), "displacement": ("m", 1.0), "force": ("N", 1.0)}, level=0.0)
    (tmp_path / "manifest.toml").write_text(toml_text(manifest_doc(rec, "parquet", "long.parquet")))
    err = outcome(lambda: load_manifest(tmp_path / "manifest.toml"))
    assert_error(err, {str(tmp_path / "long.parquet")})
    assert f"{rows} rows, above the limit of {tables.MAX_ROWS} rows" in err.problem


def test_text_file_above_the_row_limit_is_refused(tmp_path, monkeypatch):
    """The text row limit, with the limit lowered to 50 rows (writing 10 million rows is not needed to
    test the comparison)."""
    monkeypatch.setattr(tables, "MAX_ROWS", 50)
    t = np.arange(51) * 1e-3
    rec = Record(si={"time": t, "displacement": np.sin(40 * t), "force": np.cos(40 * t)},
                 units={"time": ("s", 1.0), "displacement": ("m", 1.0), "force": ("N", 1.0)}, level=0.0)
    write_data(tmp_path / "long.txt", rec, "text")
    (tmp_path / "manifest.toml").write_text(toml_text(manifest_doc(rec, "text", "long.txt")))
    err = outcome(lambda: load_manifest(tmp_path / "manifest.toml"))
    assert_error(err, {str(tmp_path / "long.txt")})
    assert "more than 50 rows" in err.problem


def test_run_above_the_row_limit_in_total_is_refused(tmp_path, monkeypatch):
    """The row limit holds for a run's segments together (lowered to 60 rows: 2 steps of 40 in 4 segments)."""
    monkeypatch.setattr(tables, "MAX_ROWS", 60)
    t = np.arange(40) * 1e-3
    step = (t, np.sin(40 * t), np.cos(40 * t), np.cos(40 * t), np.zeros(40), 0.01, 1.0)
    run_dir = write_run(tmp_path, [("a", *step), ("b", *step)], segment_rows=20)
    err = outcome(lambda: load_run(run_dir))
    assert_error(err, {str(run_dir / "samples" / "segment-00003.parquet")})
    assert "segments up to this one hold 80 rows, above the limit of 60 rows" in err.problem


# --- the CLI ---------------------------------------------------------------------------------------------------

def _bad_manifests(folder: Path) -> dict[str, Path]:
    rec = Record(si={"time": np.arange(40) * 1e-3, "displacement": np.sin(np.arange(40) / 6.0),
                     "force": np.cos(np.arange(40) / 6.0)},
                 units={"time": ("s", 1.0), "displacement": ("mm", 1e-3), "force": ("N", 1.0)}, level=0.0)
    out = {}
    binary = folder / "binary.toml"
    binary.write_bytes(bytes(range(256)) * 4)
    out["binary"] = binary
    write_data(folder / "nan.txt", rec, "text")
    lines = (folder / "nan.txt").read_text().splitlines()
    lines[7] = "nan " + lines[7].split(" ", 1)[1]
    (folder / "nan.txt").write_text("\n".join(lines) + "\n")
    (folder / "nan.toml").write_text(toml_text(manifest_doc(rec, "text", "nan.txt")))
    out["nan"] = folder / "nan.toml"
    (folder / "syntax.toml").write_text(toml_text(manifest_doc(rec, "text", "nan.txt")) + 'oops = "unterminated\n')
    out["syntax"] = folder / "syntax.toml"
    return out


def test_cli_prints_one_error_line_and_exits_non_zero(tmp_path):
    """`pzdrig identify BAD_MANIFEST` as a real subprocess: exit code 2, one `error:` line naming the file
    and the column, no traceback, no model written."""
    pzdrig = Path(sys.executable).with_name("pzdrig")
    manifest = _bad_manifests(tmp_path)["nan"]
    proc = subprocess.run([str(pzdrig), "identify", str(manifest), "--model", "viscous",
                           "--out", str(tmp_path / "model.json")], capture_output=True, text=True, timeout=300)
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and len(errors) == 1, proc.stderr
    assert "nan.txt" in errors[0] and "column 'time'" in errors[0] and "NaN" in errors[0], errors[0]
    assert not (tmp_path / "model.json").exists()


@pytest.mark.parametrize("case, words", [("binary", ("binary.toml", "not UTF-8")),
                                         ("syntax", ("syntax.toml", "not valid TOML"))])
def test_cli_error_line_for_a_binary_or_broken_manifest(tmp_path, capsys, case, words):
    """The same CLI entry point in-process (a subprocess costs seconds of start-up per case)."""
    from pzdrig.cli import main

    manifest = _bad_manifests(tmp_path)[case]
    assert main(["identify", str(manifest), "--model", "viscous", "--out", str(tmp_path / "model.json")]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and all(word in errors[0] for word in words), errors
    assert not (tmp_path / "model.json").exists()
