"""Property tests of the manifest itself: fields of the wrong kind, unknown or wrong-dimension units,
any unit text, a truncated, garbled or binary manifest (the property and the helpers: reader_props.py)."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pzdrig.identify.dataset import load_manifest, load_sources
from pzdrig.identify.errors import DataError
from pzdrig.identify.units import DIMENSIONS, parse_unit
from reader_props import (
    BYTE_OPS,
    KINDS,
    ROLE_DIMENSION,
    ROLES,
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
)

WRONG_UNITS = {"time": ["m", "N", "Hz", "mm/s"], "displacement": ["s", "N", "mm/s", "m^2"],
               "velocity": ["m", "s", "m/s^2", "N*s/m"], "force": ["kg", "N*m", "Pa", "V"]}
UNKNOWN_UNITS = ["furlong", "xyz", "mm/", "/s", "kmm", "m^99", "N**-7", "m s s s s s s s s s s s s s s s s s s s s s s s"
                 "s s s s s s s s s s s s s s s s", "mm\x00"]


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
