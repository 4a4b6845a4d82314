"""Acceptance on real data (../shared UTFSM MR damper) and on the simulated rig's sample_logs.

Skips cleanly when ../shared or sample_logs/rig.sim are absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from identify.jobs import run_identification

REPO = Path(__file__).resolve().parents[2]
SIM_RUN = REPO / "sample_logs" / "characterisation-sim"


def test_spencer_predicts_held_out_frequency(mr_damper_manifest):
    """Global spencer fit without the 0.25 Hz tests predicts them; far better than a viscous model."""
    spencer = run_identification([mr_damper_manifest], "spencer", None, seed=0, holdout=("frequency", 0.25),
                                 make_plots=False)
    viscous = run_identification([mr_damper_manifest], "viscous", None, seed=0, holdout=("frequency", 0.25),
                                 make_plots=False)
    held = spencer.heldout["mean"]["one_cycle_rmse_over_max"]
    assert len(spencer.heldout["per_test"]) == 5
    assert held < 0.12  # measured 0.094 (the original authors' global fit: about 0.10)
    assert held < 0.5 * viscous.heldout["mean"]["one_cycle_rmse_over_max"]
    assert spencer.heldout["mean"]["r2"] > 0.97
    exp = spencer.controller_export
    assert exp["u_at_c_min"] == 0.0 and exp["u_at_c_max"] == 1.0 and exp["inverse_map"]["direction"] == "increasing"
    # c_eq of the model at the tested conditions follows the measured c_eq
    for row in exp["c_eq_table"]:
        assert row["c_eq_model_n_s_per_m"] == pytest.approx(row["c_eq_measured_n_s_per_m"], rel=0.2)


def test_spencer_scaled_beats_spencer_on_held_out_frequency(mr_damper_manifest):
    """The amplitude-scaled Spencer model (the best `auto` model on these data) predicts the held-out
    0.25 Hz tests better than plain spencer, and its export is usable by the controller."""
    scaled = run_identification([mr_damper_manifest], "spencer-scaled", None, seed=0,
                                holdout=("frequency", 0.25), make_plots=False)
    held = scaled.heldout["mean"]["one_cycle_rmse_over_max"]
    assert len(scaled.heldout["per_test"]) == 5
    # measured 0.066 (spencer: 0.094; model-free floor of this fold, bench/identify_floor.py: 0.050);
    # the goal 0.05 is not reached
    assert held < 0.072
    assert scaled.mean_metrics["one_cycle_rmse_over_max"] < 0.045  # fitted tests: 0.038 (all 20: 0.0435)
    assert scaled.heldout["mean"]["r2"] > 0.99
    exp = scaled.controller_export
    assert exp["u_at_c_min"] == 0.0 and exp["u_at_c_max"] == 1.0 and exp["inverse_map"]["direction"] == "increasing"
    assert not any("negative stiffness" in w for w in exp["warnings"])
    for row in exp["c_eq_table"]:
        assert row["c_eq_model_n_s_per_m"] == pytest.approx(row["c_eq_measured_n_s_per_m"], rel=0.15)


def test_sim_rig_c_eq_within_5_percent_of_truth():
    if not (SIM_RUN / "run.json").is_file():
        pytest.skip(f"no simulated-rig run at {SIM_RUN}")
    damper = pytest.importorskip("rig.sim.damper", reason="rig.sim.damper (simulator truth) not available")
    result = run_identification([SIM_RUN], "viscous", None, seed=0, make_plots=False)
    errors = []
    for row, rec in zip(result.controller_export["c_eq_table"], result.tests, strict=True):
        truth = damper.equivalent_damping_true(float(np.clip(row["input"], -20.0, 150.0)),
                                               rec.nominal_amplitude_m or rec.amplitude_m,
                                               rec.nominal_frequency_hz or rec.frequency_hz,
                                               float(np.mean(rec.temperature_c)) if rec.temperature_c else 40.0)
        errors.append(row["c_eq_model_n_s_per_m"] / truth - 1.0)
    assert len(errors) >= 2
    assert np.max(np.abs(errors)) < 0.05, f"c_eq relative errors {np.round(errors, 4)}"
