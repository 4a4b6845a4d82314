"""The grey-box PZD model identified from simulated-rig records (``rig.sim.records``, sensor noise on):
it predicts a held-out record's force and the force's rise time after voltage steps at constant velocity,
and its identified values land on the simulator's (a check of the identification; the fit starts from
generic, data-scaled values)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pzd_helpers import fitted_pzd
from pzdrig.identify.export_pzd import equivalent_damping, export_document
from pzdrig.identify.kernels import make_state, step
from pzdrig.identify.model_pzd import PARAM_NAMES, PzdModel, initial_values, nrmse
from pzdrig.identify.step_times import force_step_times
from pzdrig.rig.sim import records as rec
from pzdrig.rig.sim.damper import equivalent_damping_true


@pytest.fixture(scope="module")
def fitted() -> PzdModel:
    return fitted_pzd()


def test_held_out_random_record_nrmse(fitted: PzdModel) -> None:
    for dwell in (0.001, 0.01):  # command switching every ms, and random dwell
        held = rec.held_out_record(4.0, seed=77, noise=True, mean_dwell_s=dwell)
        pred = fitted.simulate([held])[0]
        assert nrmse(pred, held.force_n) <= 0.08, dwell
    # the start alone is far off: the fit did the work
    start = PzdModel(initial_values([held]))
    assert nrmse(start.simulate([held])[0], held.force_n) > 0.3


@pytest.mark.parametrize("velocity_m_s", [0.02, 0.15])
def test_t63_after_voltage_steps_within_1ms(fitted: PzdModel, velocity_m_s: float) -> None:
    x, u, steps = rec.step_voltage_on_triangle(0.02, velocity_m_s, -20.0, 150.0)
    truth = rec.simulate_record("steps", x, u)
    pred = fitted.simulate([truth])[0]
    for k in steps:
        t_step = truth.time_s[k] - 1e-3
        a = force_step_times(truth.time_s, truth.force_n, t_step, t_step + 0.02 / velocity_m_s)
        b = force_step_times(truth.time_s, pred, t_step, t_step + 0.02 / velocity_m_s)
        assert a["t63_s"] > 0.005  # a real transient (stack lag + slew + chamber compliance)
        assert abs(b["t63_s"] - a["t63_s"]) <= 1e-3, (k, a, b)
        assert abs(b["t90_s"] - a["t90_s"]) <= 2e-3, (k, a, b)


def test_identified_values_near_the_simulator(fitted: PzdModel) -> None:
    v = fitted.values
    # amplifier rate = min(slew 10 kV/s, 0.25 A / 7 uF); stack lag 3 ms; closing per volt d / h_open
    assert v["amp_rate_v_s"] == pytest.approx(10_000.0, rel=0.05)
    assert v["stack_tau_s"] == pytest.approx(0.003, rel=0.1)
    assert v["gap_kappa_per_v"] == pytest.approx(0.8317e-6 / 145.13e-6, rel=0.02)
    assert v["area_ratio"] == pytest.approx(0.75, rel=0.02)
    assert v["hyst_alpha"] == pytest.approx(0.2, rel=0.1)
    a1 = math.pi / 4 * 0.032**2
    assert v["k1_n_m"] == pytest.approx(0.6e9 * a1**2 / (a1 * 0.05 + 5e-5), rel=0.05)
    assert set(v) == set(PARAM_NAMES)


def test_export_map_matches_the_simulators_c_eq(fitted: PzdModel) -> None:
    doc = export_document(fitted, voltages_v=np.array([-20.0, 60.0, 150.0]))
    assert doc["c_min_n_s_per_m"] == pytest.approx(equivalent_damping_true(-20.0, 0.022, 1.0), rel=0.05)
    assert doc["c_max_n_s_per_m"] == pytest.approx(equivalent_damping_true(150.0, 0.022, 1.0), rel=0.05)
    assert np.all(np.diff(doc["inverse_map"]["c_eq_n_s_per_m"]) > 0)
    assert doc["input_lag_s"] == 0.0 and doc["model"]["coeffs"] == fitted.coeffs().tolist()
    assert equivalent_damping(fitted, 100.0) == pytest.approx(equivalent_damping_true(100.0, 0.022, 1.0), rel=0.05)


def test_step_is_stable_and_consistent_at_1ms(fitted: PzdModel) -> None:
    """Called at 1 ms (the loop's period) or at 0.5 ms, the kernel gives the same force (internal
    sub-steps); a command switching -20 <-> 150 V every ms at 0.3 m/s stays finite and bounded."""
    coeffs = fitted.coeffs()
    forces = []
    for dt in (1e-3, 5e-4):
        st = make_state("pzd")
        n = int(round(0.5 / dt))
        f = np.empty(n + 1)
        for i in range(n + 1):
            t = i * dt
            u = 150.0 if math.ceil(t / 1e-3 - 1e-9) % 2 else -20.0  # the command of the 1 ms tick
            f[i] = step(st, coeffs, 0.01 * math.sin(30 * t), 0.3 * math.cos(30 * t), u, dt)
        forces.append(f[:: int(round(1e-3 / dt))])
    assert np.all(np.isfinite(forces[0])) and np.max(np.abs(forces[0])) < 5e4
    assert nrmse(forces[0], forces[1]) < 0.05
