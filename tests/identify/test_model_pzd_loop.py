"""The identified grey-box PZD model as a controller export in the closed loop: ``load_controller_model``
reads it and runs its kernel, and with the comfort law on seed-fig6 and iso8608-c the model in the loop
predicts the loop with the simulated PZD's own physics (same c -> U map): Wk r.m.s. within 1.5 dB,
reduced-comfort exposure within a factor 1.5."""

from __future__ import annotations

import json

import numpy as np
from pzd_helpers import fitted_pzd
from pzdrig.control.closed_loop_check import closed_loop_check
from pzdrig.identify.export import load_controller_model
from pzdrig.identify.export_pzd import export_document, validity_from_records
from pzdrig.rig.sim import records as rec


def test_export_loads_and_runs_the_same_kernel(tmp_path) -> None:
    model = fitted_pzd()
    path = tmp_path / "pzd.json"
    path.write_text(json.dumps(export_document(model, voltages_v=np.linspace(-20.0, 150.0, 9))))
    loaded = load_controller_model(path)
    held = rec.held_out_record(2.0, seed=5, noise=False)
    trace = loaded.force_trace(held.time_s, held.displacement_m, held.velocity_m_s, held.voltage_command_v)
    np.testing.assert_array_equal(trace, model.simulate([held])[0])
    assert len(loaded.make_state()) >= 11 and loaded.input_lag_s == 0.0
    c_mid = np.sqrt(loaded.c_min * loaded.c_max)
    assert -20.0 < loaded.input_for_damping(c_mid) < 150.0


def test_model_in_the_loop_predicts_the_simulated_pzd(tmp_path) -> None:
    model = fitted_pzd()
    train = rec.identification_records(duration_s=3.0, seed=3, noise=False)
    path = tmp_path / "pzd.json"
    path.write_text(json.dumps(export_document(model, validity=validity_from_records(train))))
    rows = closed_loop_check(path, scenarios=("seed-fig6", "iso8608-c"), law="comfort")
    for row in rows:
        assert row["model_stable"] and row["sim_pzd_stable"], row
        assert abs(row["gap_wk_db"]) <= 1.5, row
        assert 1 / 1.5 <= row["exposure_ratio"] <= 1.5, row
