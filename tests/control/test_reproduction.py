"""The paper's Section 6 claim (2.25 Hz, alpha = 1): passive about 6 min, controlled more than 9 h."""

from __future__ import annotations

import base64
import json
import subprocess
import sys

import numpy as np
import pytest
from pzdrig.control import iso2631, scenarios
from pzdrig.control.reproduction import run_case, sensitivity
from pzdrig.control.validation import run_validation


@pytest.fixture(scope="module")
def fig6_case():
    return run_case(scenarios.fig6())


def test_seed_fig6_passive_about_6_min_and_controlled_over_9_h(fig6_case) -> None:
    passive_min = 60.0 * fig6_case["passive"]["exposure_reduced_comfort_h"]
    assert 5.0 <= passive_min <= 7.0
    assert fig6_case["controlled"]["exposure_reduced_comfort_h"] > 9.0
    # the exposure follows from the 1985-weighted r.m.s. of the a_K record at 2.25 Hz
    a = fig6_case["runs"]["passive"].acc_k_m_s2[10000:]
    fundamental = np.sqrt(np.mean(a**2))
    weighted = fig6_case["passive"]["acc_k_w1985_rms_m_s2"]
    assert weighted == pytest.approx(fundamental * np.sqrt(2.25 / 4.0), rel=0.02)


def test_seed_fig6_controlled_run_is_a_semi_active_one(fig6_case) -> None:
    r = fig6_case["runs"]["controlled"]
    c = r.damping_cmd_n_s_m
    assert c.min() >= 750.0 and c.max() <= 45000.0
    # a damper only dissipates: T V >= 0 at every instant
    assert np.all(r.damper_force_n * r.rel_velocity_m_s >= -1e-9)
    # both extremes of the damping range are used
    assert (c == 750.0).mean() > 0.05 and (c == 45000.0).mean() > 0.001


def test_sensitivity_one_parameter_at_a_time() -> None:
    study = sensitivity(
        {
            "pitch_inertia_kg_m2": [1500.0, 3072.0],
            "zeta0_m": [0.0067, 0.0134],
            "c_passive_n_s_m": [1500.0, 2500.0],
            "direction": [1, -1],
        }
    )
    inertia = {row["value"]: row for row in study["pitch_inertia_kg_m2"]}
    assert inertia[1500.0]["exposure_controlled_h"] < 9.0 < inertia[3072.0]["exposure_controlled_h"]
    zeta = {row["value"]: row for row in study["zeta0_m"]}
    # the laws are homogeneous of degree 1 in the road amplitude: accelerations scale with zeta0
    for key in ("acc_k_w1985_passive_m_s2", "acc_k_w1985_controlled_m_s2"):
        assert zeta[0.0067][key] == pytest.approx(0.5 * zeta[0.0134][key], rel=1e-3)
    damping = {row["value"]: row for row in study["c_passive_n_s_m"]}
    assert damping[1500.0]["exposure_passive_h"] > damping[2500.0]["exposure_passive_h"]  # above resonance
    assert damping[1500.0]["acc_k_w1985_controlled_m_s2"] == damping[2500.0]["acc_k_w1985_controlled_m_s2"]
    direction = {row["value"]: row for row in study["direction"]}
    assert direction[-1]["exposure_controlled_h"] < 9.0 < direction[1]["exposure_controlled_h"]  # see README


def test_run_validation_report_is_json_with_png_plots() -> None:
    report = run_validation("seed-fig6")
    text = json.dumps(report)
    assert report["exposure_passive_h"] == pytest.approx(
        iso2631.reduced_comfort_exposure_h(report["passive"]["acc_k_w1985_rms_m_s2"])
    )
    assert report["identified"] is None and report["controlled_damper"] == "ideal"
    assert base64.b64decode(report["plots"]["acc_k_time"])[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(text) > 1000
    with pytest.raises(ValueError, match="seed-fig6"):
        run_validation("no-such-scenario")


def test_cli_simulate_ends_with_json_line(tmp_path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pzdrig.cli",
            "simulate",
            "--scenario",
            "seed-fig6",
            "--json",
            "--plot-dir",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    last = json.loads(proc.stdout.strip().splitlines()[-1])
    assert 5.0 / 60 <= last["exposure_passive_h"] <= 7.0 / 60
    assert last["exposure_controlled_h"] > 9.0
    assert (tmp_path / "seed-fig6-acc_k_time.png").read_bytes()[:4] == b"\x89PNG"
    bad = subprocess.run(
        [sys.executable, "-m", "pzdrig.cli", "simulate", "--damper", str(tmp_path / "missing.json")],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert bad.returncode == 2 and "missing.json" in bad.stderr


def _export_document(model) -> dict:
    """A pzdrig.controller-model/1 document carrying the reference model's coefficients."""
    c = np.geomspace(model.c_min, model.c_max, 40)
    return {
        "schema": "pzdrig.controller-model/1",
        "model": {"name": "viscous", "coeffs": model.coeffs.tolist()},
        "c_min_n_s_per_m": model.c_min,
        "c_max_n_s_per_m": model.c_max,
        "u_at_c_min": model.u_at_c_min,
        "u_at_c_max": model.u_at_c_max,
        "input_lag_s": model.input_lag_s,
        "inverse_map": {"input": [model.input_for_damping(ci) for ci in c], "c_eq_n_s_per_m": c.tolist()},
        "validity": {"amplitude_m": [0.022, 0.022], "frequency_hz": [1.0, 1.0], "velocity_m_s": [0.0, 0.138]},
    }


def test_run_validation_with_an_identify_export_file(tmp_path) -> None:
    from pzdrig.control.reference_model import sim_pzd_reference_model

    path = tmp_path / "model.json"
    path.write_text(json.dumps(_export_document(sim_pzd_reference_model(0.003))))
    report = run_validation("seed-fig6", path)
    assert report["controlled_damper"] == "identified"
    ident, ideal = report["identified"], report["ideal"]
    assert ident["stable"] and ideal["stable"]
    assert report["dampers"]["identified"]["input_lag_s"] == pytest.approx(0.003)
    assert report["dampers"]["identified"]["input_range"] == pytest.approx([-20.0, 150.0], abs=1e-6)
    # the 3 ms lag costs comfort next to the ideal damper, yet the paper's claim still holds here
    assert ident["acc_k_wk_rms_m_s2"] > 5 * ideal["acc_k_wk_rms_m_s2"]
    assert report["exposure_controlled_h"] == ident["exposure_reduced_comfort_h"] > 9.0
    assert report["comfort_gain"]["identified"]["acc_k_wk_reduction_db"] > 20.0
    assert any("1..1 Hz" in w for w in report["warnings"])
    json.dumps(report, allow_nan=False)

    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"schema": "something-else"}))
    with pytest.raises(ValueError, match="bad.json"):
        run_validation("seed-fig6", bad)
