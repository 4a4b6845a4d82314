"""Strategies, writers and checks shared by the property tests of the data readers (issue 10, 3b).

The property (tests/identify/test_reader_*.py): any manifest, data file or run directory a user could
bring (truncated, wrong units, NaN, duplicate or non-rising time, empty, binary, huge, missing columns,
wrong types, corrupt run.json or Parquet segment, TOML syntax errors, files outside the manifest's
folder) gives either a Dataset whose invariants hold (finite float64 values, strictly rising time, SI
units) or a ``DataError`` whose ``source`` names the file and, where the problem is in one column, whose
``column`` names it. Any other exception fails the test.

Deterministic by default (derandomized, fixed example counts). More examples with random seeds:
``PZDRIG_READER_EXAMPLES=2000 pytest tests/identify/test_reader_*.py``.

A uniquely named module (not conftest) so that test modules can import it in any pytest run.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from pzdrig.identify.dataset import Dataset
from pzdrig.identify.errors import DataError
from pzdrig.identify.quality import MIN_SAMPLES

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
