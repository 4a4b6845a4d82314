"""Property tests of the data files a manifest names: units to SI, cell-level faults, Parquet column
types, truncated or garbled files, a damaged real MR-damper file (the property and the helpers: reader_props.py)."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pzdrig.identify.dataset import load_manifest, load_sources
from pzdrig.identify.errors import DataError
from pzdrig.identify.quality import MIN_SAMPLES
from reader_props import (
    BYTE_OPS,
    KINDS,
    MR_DAMPER_DIR,
    assert_error,
    assert_invariants,
    assert_si,
    manifest_doc,
    mutate_bytes,
    outcome,
    reader_settings,
    records,
    toml_text,
    write_data,
    write_text_table,
)

BAD_CELLS = ["abc", "--", "0x1F", "1e", "true", "1.2.3", "N/A?"]
HUGE = [1e308, -1e308, 1.7976931348623157e308, 1e300]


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
