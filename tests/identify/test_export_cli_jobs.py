"""Controller export (schema, c_eq(U), inverse map, stepper in a numba loop), the job entry point
and the CLI (identify / predict) on data written in the manifest and run formats."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from id_synth import synthetic_tests, write_manifest, write_run
from pzdrig.identify import kernels
from pzdrig.identify.errors import ModelFileError
from pzdrig.identify.export import SCHEMA, load_controller_model, write_export
from pzdrig.identify.jobs import run_identification

from pzdrig.numba_cache import cached_njit

CONDITIONS = [(u, amp, freq) for u in (0.0, 0.5, 1.0) for amp, freq in ((0.01, 1.0), (0.005, 3.0))]


@pytest.fixture
def viscous_run(tmp_path, viscous_linear_model):
    return write_run(tmp_path, synthetic_tests(viscous_linear_model, CONDITIONS, noise_frac=0.01, seed=2))


@pytest.fixture
def viscous_result(viscous_run):
    events = []
    result = run_identification([viscous_run], "viscous", None, seed=1, progress=lambda f, m: events.append((f, m)))
    return result, events


def test_job_result_and_progress(viscous_result):
    result, events = viscous_result
    fractions = [f for f, _ in events]
    assert fractions[0] == 0.0 and fractions[-1] == 1.0 and fractions == sorted(fractions)
    json.dumps(result.to_dict())  # JSON-able
    assert set(result.plots) == {"loops_force_displacement.png", "loops_force_velocity.png", "c_eq.png"}
    assert all(png.startswith(b"\x89PNG") for png in result.plots.values())
    assert "[[Variables]]" in result.report_text and "c[u=0]" in result.report_text
    assert result.mean_metrics["r2"] > 0.99


def test_export_maps_damping_to_input(viscous_result, tmp_path):
    result, _ = viscous_result
    doc = result.controller_export
    assert doc["schema"] == SCHEMA
    # c(U) = 2000 + 8000 U (piecewise fit over 3 levels): c_eq of a viscous damper is c
    assert doc["c_min_n_s_per_m"] == pytest.approx(2000.0, rel=0.02) and doc["u_at_c_min"] == 0.0
    assert doc["c_max_n_s_per_m"] == pytest.approx(10000.0, rel=0.02) and doc["u_at_c_max"] == 1.0
    for row in doc["c_eq_table"]:
        assert row["c_eq_model_n_s_per_m"] == pytest.approx(2000.0 + 8000.0 * row["input"], rel=0.02)
        assert row["c_eq_measured_n_s_per_m"] == pytest.approx(2000.0 + 8000.0 * row["input"], rel=0.02)
    assert doc["validity"]["frequency_hz"] == pytest.approx([1.0, 3.0], rel=1e-3)
    assert doc["validity"]["temperature_c"] == [40.0, 45.0]
    assert doc["provenance"]["sources"][0]["run_id"] == "run-0001"
    path = tmp_path / "model.json"
    write_export(doc, path)
    model = load_controller_model(path)
    assert model.input_for_damping(6000.0) == pytest.approx(0.5, abs=0.02)
    assert model.input_for_damping(1.0) == model.u_at_c_min  # clamped
    us = [model.input_for_damping(c) for c in np.linspace(model.c_min, model.c_max, 50)]
    assert np.all(np.diff(us) >= 0)


@cached_njit
def _loop(coeffs, states, n_steps, dt):
    total = 0.0
    for i in range(n_steps):
        t = i * dt
        for d in range(states.shape[0]):
            x = 0.01 * np.sin(2 * np.pi * 1.5 * t + d)
            v = 0.01 * 2 * np.pi * 1.5 * np.cos(2 * np.pi * 1.5 * t + d)
            total += kernels.step(states[d], coeffs, x, v, 0.5, dt)
    return total


def test_stepper_inside_numba_loop(viscous_result, tmp_path):
    result, _ = viscous_result
    path = tmp_path / "model.json"
    write_export(result.controller_export, path)
    model = load_controller_model(path)
    states = np.stack([model.make_state(), model.make_state()])
    _loop(model.coeffs, states, 10, 1e-3)
    t = np.arange(2000) * 1e-3
    x, v = 0.01 * np.sin(2 * np.pi * 1.5 * t), 0.01 * 2 * np.pi * 1.5 * np.cos(2 * np.pi * 1.5 * t)
    f = model.force_trace(t, x, v, np.full_like(t, 0.5))
    np.testing.assert_allclose(f, 6000.0 * v + result.fit.model.base_value("f0", 0.5), rtol=0.03, atol=3.0)


def test_bad_model_file(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"schema": "something/2"}))
    with pytest.raises(ModelFileError, match="schema"):
        load_controller_model(path)


def test_cli_identify_and_predict(tmp_path, viscous_linear_model):
    data = tmp_path / "data"
    data.mkdir()
    manifest = write_manifest(data, synthetic_tests(viscous_linear_model, CONDITIONS, noise_frac=0.01, seed=4),
                              velocity=False)
    out = tmp_path / "model.json"
    run = subprocess.run([sys.executable, "-m", "pzdrig.cli", "identify", str(manifest), "--model", "viscous",
                          "--out", str(out), "--seed", "2", "--holdout-frequency-hz", "3"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "[[Metrics: held-out tests]]" in run.stdout and out.is_file()
    assert json.loads(out.read_text())["schema"] == SCHEMA
    pred_dir = tmp_path / "pred"
    run = subprocess.run([sys.executable, "-m", "pzdrig.cli", "predict", str(out), str(manifest), "--out",
                          str(pred_dir), "--json"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout.strip().splitlines()[-1])
    assert len(summary["tests"]) == len(CONDITIONS) and summary["mean"]["r2"] > 0.98
    csvs = sorted(pred_dir.glob("*.csv"))
    assert len(csvs) == len(CONDITIONS)
    frame = pd.read_csv(csvs[0])
    assert list(frame.columns) == ["time_s", "force_measured_n", "force_predicted_n"]


def test_cli_bad_input_exit_code(tmp_path):
    manifest = tmp_path / "manifest.toml"
    manifest.write_text('[input]\nname = "v"\nunit = "V"\n[format]\nkind = "text"\ncolumns = ["time", "displacement", '
                        '"force"]\nunits = { time = "s", displacement = "mm", force = "N" }\n')
    run = subprocess.run([sys.executable, "-m", "pzdrig.cli", "identify", str(manifest), "--out",
                          str(tmp_path / "m.json")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and "empty manifest" in run.stderr and "manifest.toml" in run.stderr
