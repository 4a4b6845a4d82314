"""Units, the manifest reader, the run reader, and bad-input errors naming file, column and problem."""

from __future__ import annotations

import re

import numpy as np
import pytest
from id_synth import synthetic_tests, write_manifest, write_run
from pzdrig.identify.dataset import load_manifest, load_run, load_sources
from pzdrig.identify.errors import DataError
from pzdrig.identify.units import UnitError, to_si_factor


@pytest.mark.parametrize("unit, factor", [("mm", 1e-3), ("mm/s", 1e-3), ("m/s", 1.0), ("N", 1.0), ("kN", 1e3),
                                          ("s", 1.0), ("ms", 1e-3), ("V", 1.0), ("A", 1.0), ("mA", 1e-3),
                                          ("N*s/m", 1.0), ("kN*s/m", 1e3), ("m/s^2", 1.0), ("in", 0.0254),
                                          ("lbf", 4.4482216152605)])
def test_unit_factors(unit, factor):
    assert to_si_factor(unit) == pytest.approx(factor)


@pytest.mark.parametrize("unit", ["furlong", "mm/", "kmm", "/s"])
def test_unknown_unit_raises(unit):
    with pytest.raises(UnitError, match="unknown unit"):
        to_si_factor(unit)


@pytest.fixture
def two_tests(viscous_linear_model):
    return synthetic_tests(viscous_linear_model, [(0.0, 0.01, 1.0), (1.0, 0.01, 1.0)], cycles=4)


@pytest.mark.parametrize("kind", ["text", "csv", "parquet"])
def test_manifest_converts_to_si(tmp_path, two_tests, kind):
    manifest = write_manifest(tmp_path, two_tests, kind=kind)
    data = load_manifest(manifest)
    assert [t.name for t in data.tests] == [t[0] for t in two_tests]
    rec = data.tests[1]
    np.testing.assert_allclose(rec.displacement_m, two_tests[1][2], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(rec.velocity_m_s, two_tests[1][3], rtol=1e-6, atol=1e-12)
    assert rec.level == 1.0 and rec.amplitude_m == pytest.approx(0.01) and rec.frequency_hz == 1.0
    assert len(data.provenance[0]["sha256"]) == 64


def test_manifest_kilonewton_and_milliamp(tmp_path, two_tests):
    scaled = [(n, t, x, v, f / 1000.0, u * 1000.0, a, fr) for n, t, x, v, f, u, a, fr in two_tests]
    manifest = write_manifest(tmp_path, scaled, units={"time": "s", "displacement": "mm", "velocity": "mm/s",
                                                       "force": "kN"}, input_unit="mA")
    data = load_manifest(manifest)
    np.testing.assert_allclose(data.tests[1].force_n, two_tests[1][4], rtol=1e-6)
    assert data.tests[1].level == pytest.approx(1.0)


def _error(manifest) -> DataError:
    with pytest.raises(DataError) as info:
        load_sources([manifest])
    return info.value


def test_missing_column_named(tmp_path, two_tests):
    manifest = write_manifest(tmp_path, two_tests, kind="csv")
    text = manifest.read_text().replace('"force"]', '"force", "temperature"]').replace(
        'force = "N" }', 'force = "N", temperature = "degC" }')
    manifest.write_text(text)
    err = _error(manifest)
    assert err.column == "temperature" and "missing column" in err.problem and two_tests[0][0] in err.source


def test_unknown_unit_named(tmp_path, two_tests):
    manifest = write_manifest(tmp_path, two_tests)
    manifest.write_text(manifest.read_text().replace('force = "N"', 'force = "furlong"'))
    err = _error(manifest)
    assert err.column == "force" and "unknown unit" in err.problem and "manifest.toml" in err.source


def test_nan_named(tmp_path, two_tests):
    name, t, x, v, f, u, a, fr = two_tests[1]
    f = f.copy()
    f[37] = np.nan
    manifest = write_manifest(tmp_path, [two_tests[0], (name, t, x, v, f, u, a, fr)], kind="csv")
    err = _error(manifest)
    assert err.column == "force" and "NaN" in err.problem and "row 37" in err.problem and name in err.source


def test_non_monotonic_time_named(tmp_path, two_tests):
    name, t, x, v, f, u, a, fr = two_tests[0]
    t = t.copy()
    t[100] = t[98]
    manifest = write_manifest(tmp_path, [(name, t, x, v, f, u, a, fr)])
    err = _error(manifest)
    assert err.column == "time" and "not strictly increasing" in err.problem and name in err.source


def test_constant_signal_named(tmp_path, two_tests):
    name, t, x, v, f, u, a, fr = two_tests[0]
    manifest = write_manifest(tmp_path, [(name, t, x, v, np.full_like(f, 12.5), u, a, fr)])
    err = _error(manifest)
    assert err.column == "force" and "constant signal" in err.problem


def test_too_few_cycles_named(tmp_path, viscous_linear_model):
    from pzdrig.identify.jobs import prepare_dataset

    short = synthetic_tests(viscous_linear_model, [(1.0, 0.01, 1.0)], cycles=1.6)
    data = load_manifest(write_manifest(tmp_path, short))
    with pytest.raises(DataError) as info:
        prepare_dataset(data)
    assert info.value.column == "displacement" and "fewer than 2 steady cycles" in info.value.problem
    assert short[0][0] in info.value.source


def test_empty_manifest_named(tmp_path):
    manifest = tmp_path / "manifest.toml"
    manifest.write_text('[input]\nname = "voltage"\nunit = "V"\n[format]\nkind = "text"\n'
                        'columns = ["time", "displacement", "force"]\nunits = { time = "s", displacement = "mm", force = "N" }\n')
    err = _error(manifest)
    assert "empty manifest" in err.problem and str(manifest) in err.source


def test_run_reader_reads_steps(tmp_path, two_tests):
    run_dir = write_run(tmp_path, two_tests)
    data = load_run(run_dir)
    assert len(data.tests) == 2 and data.input_unit == "V"
    assert data.tests[1].level == 1.0 and data.tests[1].frequency_hz == 1.0
    assert data.tests[1].amplitude_m == pytest.approx(0.01)
    np.testing.assert_allclose(data.tests[1].force_n, two_tests[1][4])
    assert data.tests[1].damper_temperature_c[0] == 41.0
    # by run id against a data dir
    data_dir = tmp_path / "data"
    (data_dir / "runs").mkdir(parents=True)
    run_dir.rename(data_dir / "runs" / run_dir.name)
    again = load_sources([run_dir.name], data_dir)
    assert [t.name for t in again.tests] == [t.name for t in data.tests]
    assert again.provenance[0]["run_id"] == "run-0001"


def test_run_reader_missing_column(tmp_path, two_tests):
    import pandas as pd

    run_dir = write_run(tmp_path, two_tests)
    seg = sorted((run_dir / "samples").glob("*.parquet"))[0]
    pd.read_parquet(seg).drop(columns=["force_n"]).to_parquet(seg)
    with pytest.raises(DataError) as info:
        load_run(run_dir)
    assert info.value.column == "force_n" and seg.name in info.value.source


@pytest.mark.parametrize("unit, dimension", [("N", "time"), ("mm/s", "length"), ("s", "force"), ("m", "velocity"),
                                             ("N*m", "force")])
def test_unit_of_the_wrong_dimension_raises(unit, dimension):
    with pytest.raises(UnitError, match=f"wrong unit '{re.escape(unit)}'.*expected a {dimension}"):
        to_si_factor(unit, dimension)


@pytest.mark.parametrize("unit, dimension", [("mm", "length"), ("in/s", "velocity"), ("kN", "force"), ("ms", "time"),
                                             ("mA", ("voltage", "current"))])
def test_unit_of_the_expected_dimension_passes(unit, dimension):
    assert to_si_factor(unit, dimension) == to_si_factor(unit)


def test_unit_exponent_limit():
    with pytest.raises(UnitError, match=r"exponent 999 is beyond \+-4"):
        to_si_factor("m^999")
