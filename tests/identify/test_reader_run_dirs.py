"""Property tests of pzdrig run directories: run.json fields, damaged Parquet segments, cut or garbled
files, a damaged copy of the recorded sample run (the property and the helpers: reader_props.py)."""

from __future__ import annotations

import json
import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given
from hypothesis import strategies as st
from id_synth import write_run
from pzdrig.identify.dataset import load_run, load_sources
from pzdrig.identify.errors import DataError
from reader_props import (
    BYTE_OPS,
    SIM_RUN,
    assert_error,
    assert_invariants,
    mutate_bytes,
    outcome,
    reader_settings,
    records,
)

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
