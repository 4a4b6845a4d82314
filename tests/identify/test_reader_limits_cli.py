"""The readers' size limits (huge files refused on their size, never loaded) and the CLI's one
`error:` line for bad input (helpers: reader_props.py)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from id_synth import write_run
from pzdrig.identify import tables
from pzdrig.identify.dataset import load_manifest, load_run, load_sources
from reader_props import (
    ROLES,
    Record,
    assert_error,
    manifest_doc,
    outcome,
    toml_text,
    write_data,
)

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
