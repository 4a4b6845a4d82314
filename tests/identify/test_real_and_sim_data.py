"""Acceptance on real data (../shared UTFSM MR damper) and on the simulated rig's sample_logs.

Skips cleanly when ../shared or sample_logs/rig.sim are absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pzdrig.identify.jobs import run_identification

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
    damper = pytest.importorskip("pzdrig.rig.sim.damper", reason="rig.sim.damper (simulator truth) not available")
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


LAG_RUN = REPO / "sample_logs" / "input-lag-sim"


def test_sim_rig_input_lag_matches_the_simulator_truth():
    """sample_logs/input-lag-sim switches the stack between each characterisation voltage and 77.143 V
    every 0.35 s while the actuator runs; with characterisation-sim for the levels, the identified input
    lag agrees with the lag that the simulator's own noise-free chain (amplifier slew, stack lag, valve)
    implies for the same model: its 95 % interval holds it."""
    if not ((SIM_RUN / "run.json").is_file() and (LAG_RUN / "run.json").is_file()):
        pytest.skip(f"no simulated-rig runs at {SIM_RUN} and {LAG_RUN}")
    response = pytest.importorskip("pzdrig.rig.sim.response", reason="rig.sim (simulator truth) not available")
    import json

    from pzdrig.identify.dataset import load_run
    from pzdrig.identify.input_lag import lag_implied_by

    result = run_identification([SIM_RUN, LAG_RUN], "spencer", None, seed=0, make_plots=False)
    lag = result.fit.input_lag
    assert lag is not None and len(lag.tests) == 7  # the 77.143 V step does not switch
    assert result.controller_export["input_lag_identified"] is True
    # the simulator's truth for the same commands and motion
    records = load_run(LAG_RUN).tests
    truth = response.run_truth_forces(json.loads((LAG_RUN / "run.json").read_text())["steps"], records)
    prepared = {t.name: t for t in result.tests}
    run_tests = [prepared[record.name] for record in records]
    for test, force in zip(run_tests, truth, strict=True):
        steady = test.steady_slice
        # the truth reproduces the recorded force to the sensor noise (a check of the truth itself)
        assert np.sqrt(np.mean((test.force_n[steady] - force[steady]) ** 2)) < 0.03 * np.max(np.abs(test.force_n))
    equivalent = lag_implied_by(result.fit.model, run_tests, truth)
    assert lag.ci95_s[0] <= equivalent.tau_s <= lag.ci95_s[1], (lag, equivalent.tau_s)
    assert 0.002 < equivalent.tau_s < 0.02  # stack lag 3 ms + half the slew of 24..97 V at 10 kV/s
