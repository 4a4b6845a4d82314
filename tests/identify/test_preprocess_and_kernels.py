"""Preprocessing, summaries (c_eq), metrics and the numba kernels against analytic answers."""

from __future__ import annotations

import numpy as np
import pytest
from id_synth import SCALES, sine
from pzdrig.identify import kernels
from pzdrig.identify.dataset import TestRecord
from pzdrig.identify.metrics import metrics_for_test
from pzdrig.identify.models import DamperModel
from pzdrig.identify.models_spencer import SPENCER_SCALED_STATE
from pzdrig.identify.preprocess import prepare
from pzdrig.identify.summary import summarise_test


def _record(t, x, v, f, u=1.0, freq=None, name="synthetic"):
    return TestRecord(name=name, time_s=t, displacement_m=x, velocity_m_s=v, force_n=f,
                      input_u=np.full_like(t, u), frequency_hz=freq, source=name)


def test_velocity_derived_offset_removed_and_cycles_found():
    t, x, v = sine(0.01, 2.0, cycles=6.3)
    rec = _record(t, x + 0.003, None, 1500.0 * v, freq=None)
    p = prepare(rec)
    assert not p.velocity_measured
    assert p.frequency_hz == pytest.approx(2.0, rel=1e-4)
    assert p.displacement_offset_m == pytest.approx(0.003, abs=1e-6)
    inner = slice(50, -50)
    np.testing.assert_allclose(p.velocity_m_s[inner], v[inner], atol=2e-3 * np.max(np.abs(v)))
    assert len(p.cycle_starts) - 1 == 6  # full cycles in 6.3 periods (phase-based boundaries)
    assert p.steady == [1, 2, 3, 4, 5]  # the first cycle is dropped as warm-up


def test_transient_cycles_dropped():
    t, x, v = sine(0.01, 1.0, cycles=8)
    ramp = np.clip(t / 2.5, 0.0, 1.0)  # amplitude ramps up over the first 2.5 cycles
    rec = _record(t, x * ramp, v * ramp, 1000.0 * v * ramp, freq=1.0)
    p = prepare(rec)
    assert p.steady[0] >= 2 and p.steady[-1] == 7  # cycles 0, 1 (40-80 % amplitude) dropped
    assert p.amplitude_m == pytest.approx(0.01, rel=0.01)


def test_level_drift_over_the_steady_cycles_is_a_warning():
    t, x, v = sine(0.01, 1.0, cycles=8.2)
    steady = prepare(_record(t, x, v, 1000.0 * v, freq=1.0, name="steady"))
    assert abs(steady.energy_drift) < 0.005 and steady.warnings == []
    # the damping rises 1.2 % per cycle (a damper still warming or settling): every cycle stays within the
    # steady-selection tolerance of the median, but the drift over them is ~7 %
    drifting = prepare(_record(t, x, v, 1000.0 * (1.0 + 0.012 * t) * v, freq=1.0, name="warming"))
    n = len(drifting.cycle_starts) - 1
    assert drifting.steady == list(range(1, n)) and n >= 7  # only the warm-up cycle is dropped
    expected = 0.012 * (n - 2) / (1.0 + 0.012 * (1 + n) / 2)  # (last - first) / median, damping ~ energy
    assert drifting.energy_drift == pytest.approx(expected, rel=0.05)
    assert len(drifting.warnings) == 1
    assert "warming, column force: not stationary" in drifting.warnings[0]
    assert f"{100 * drifting.energy_drift:+.1f} % over the {n - 1} steady cycles" in drifting.warnings[0]


def test_c_eq_of_viscous_damper_is_its_damping():
    t, x, v = sine(0.02, 0.5, cycles=5, points_per_cycle=1000)
    p = prepare(_record(t, x, v, 3456.0 * v, freq=0.5))
    assert summarise_test(p)["c_eq_n_s_per_m"] == pytest.approx(3456.0, rel=2e-3)


def test_metrics_zero_for_perfect_and_known_for_scaled():
    t, x, v = sine(0.02, 0.5, cycles=5)
    f = 3000.0 * v + 200.0 * np.sign(v)
    p = prepare(_record(t, x, v, f, freq=0.5))
    perfect = metrics_for_test(p, p.force_n)
    assert perfect["one_cycle_rmse_over_max"] == 0.0 and perfect["r2"] == 1.0 and perfect["e_t"] == 0.0
    scaled = metrics_for_test(p, 1.1 * p.force_n)
    assert scaled["energy_error"] == pytest.approx(0.1, rel=1e-6)
    rms = np.sqrt(np.mean(p.force_n[p.cycle_slice(p.steady[-1])] ** 2))
    assert scaled["one_cycle_rmse_over_max"] == pytest.approx(0.1 * rms / np.max(np.abs(p.force_n[p.cycle_slice(p.steady[-1])])), rel=1e-6)


@pytest.mark.parametrize("n", [1.0, 2.0])
@pytest.mark.parametrize("gamma_frac", [0.0, 0.3, 0.5, 0.9, 2.0])
def test_exact_z_flow_matches_fine_backward_euler(n, gamma_frac):
    flow = kernels.z_flow1 if n == 1.0 else kernels.z_flow2
    for z0 in (-0.95, -0.3, 0.0, 0.6):
        for ds in (8e-4, -5e-4, 2e-5):
            z = z0
            for _ in range(4000):
                z, _ = kernels.z_update(z, ds / 4000, 3000.0, gamma_frac, n)
            assert flow(z0, ds, 3000.0, gamma_frac)[0] == pytest.approx(z, abs=2e-3)


@pytest.mark.parametrize("name", ["viscous", "bingham", "tanh", "bouc-wen", "spencer", "spencer-scaled"])
def test_step_kernel_equals_record_simulation_and_converges(name):
    model = DamperModel.create(name, SCALES, [1.0], dependence={})
    t, x, v = sine(0.01, 1.0, cycles=2, points_per_cycle=500)
    u = np.ones_like(t)
    whole = model.simulate(t, x, v, u)
    state = kernels.make_state()
    coeffs = model.coeffs()
    stepped = np.array([kernels.step(state, coeffs, x[i], v[i], u[i], t[i] - t[i - 1] if i else 0.0)
                        for i in range(len(t))])
    np.testing.assert_array_equal(whole, stepped)
    assert np.all(np.isfinite(whole))
    # a 10x finer time step changes the force by little (consistent discretisation)
    tf, xf, vf = sine(0.01, 1.0, cycles=2, points_per_cycle=5000)
    fine = model.simulate(tf, xf, vf, np.ones_like(tf))[::10]
    assert np.max(np.abs(fine - whole)[250:]) < 0.02 * np.max(np.abs(fine))


def test_viscous_force_and_input_lag():
    model = DamperModel.create("viscous", SCALES, [0.0, 1.0], dependence={"c": "linear"}, input_lag_s=0.01)
    model.values = {"c[u=0]": 1000.0, "c[u=1]": 5000.0, "f0": 0.0}
    t = np.arange(0, 0.1, 1e-3)
    v = np.full_like(t, 0.1)
    u = (t >= 0.02).astype(float)
    f = model.simulate(t, v * t, v, u)
    assert f[0] == pytest.approx(100.0)
    i = int(round(0.03 / 1e-3))  # one time constant after the step: 63 % of the way
    # the input is held at its end-of-step value over each step, so the lag starts one step early
    expected = 0.1 * (1000.0 + 4000.0 * (1 - np.exp(-(t[i] - 0.019) / 0.01)))
    assert f[i] == pytest.approx(expected, rel=0.02)
    assert f[-1] == pytest.approx(500.0, rel=1e-3)


def test_piecewise_and_quadratic_dependence():
    model = DamperModel.create("viscous", SCALES, [0.0, 0.5, 1.0], dependence={"c": "piecewise"})
    model.values = {"c[u=0]": 1000.0, "c[u=0.5]": 4000.0, "c[u=1]": 5000.0, "f0": 0.0}
    assert model.base_value("c", 0.25) == pytest.approx(2500.0)
    assert model.base_value("c", 2.0) == pytest.approx(5000.0)  # clamped outside the levels
    quad = DamperModel.create("viscous", SCALES, [0.0, 0.5, 1.0], dependence={"c": "quadratic"})
    quad.values = {"c[u=0]": 1000.0, "c[u=0.5]": 4000.0, "c[u=1]": 5000.0, "f0": 0.0}
    # the parabola through the three knots: 1000 + 8000 u - 4000 u^2
    assert quad.base_value("c", 0.25) == pytest.approx(1000.0 + 8000.0 * 0.25 - 4000.0 * 0.0625)


def test_spencer_scaled_is_self_similar_in_stroke_and_frequency():
    """With A ~ 1/X, c0, c1 ~ 1/V (p_c1 = 1), no stiffness and no force lag, the force over a cycle is the same
    function of phase for any stroke X and frequency; plain spencer is not."""
    values = {"alpha": 500.0, "c0": 3000.0, "k0": 0.0, "c1": 40000.0, "k1": 0.0, "A": 2000.0, "gamma_frac": 0.6,
              "f0": 0.0, "p_c1": 1.0, "p_alpha": 0.0, "tau_f": 0.0, "kappa_x": 0.0, "kappa_z": 0.0, "a_dir": 0.0}
    cycles = {}
    for name in ("spencer-scaled", "spencer"):
        model = DamperModel.create(name, SCALES, [1.0], dependence={})
        model.values = {k: v for k, v in values.items() if k in model.values}
        for amp, freq in ((0.02, 0.25), (0.004, 3.0)):
            t, x, v = sine(amp, freq, cycles=3, points_per_cycle=2000)
            cycles[name, amp] = model.simulate(t, x, v, np.ones_like(t))[-2000:]  # last cycle
    scaled = np.max(np.abs(cycles["spencer-scaled", 0.02] - cycles["spencer-scaled", 0.004]))
    plain = np.max(np.abs(cycles["spencer", 0.02] - cycles["spencer", 0.004]))
    assert scaled < 0.01 * np.max(np.abs(cycles["spencer-scaled", 0.02]))
    assert plain > 0.1 * np.max(np.abs(cycles["spencer", 0.02]))


@pytest.mark.parametrize(("name", "stiffness"), [("bouc-wen", ("k0",)), ("spencer", ("k0", "k1")),
                                                 ("spencer-scaled", ("k0", "k1"))])
def test_hysteretic_model_stiffness_bounded_non_negative(name, stiffness):
    """A negative stiffness (e.g. -450 kN/m fitted once) makes a closed loop diverge: bounds are >= 0."""
    model = DamperModel.create(name, SCALES, [0.0, 1.0])
    for k in stiffness:
        assert model.spec(k).lo == 0.0 and model.spec(k).hi > 0.0


def test_amplitude_tracker_gives_stroke_and_velocity_amplitude_despite_noise():
    """X and V of the last half-cycle: half the travel between extremes and the largest |v|, with
    velocity noise and a displacement offset; noise around a reversal does not end a half-cycle."""
    rng = np.random.default_rng(4)
    for amp, freq in ((0.025, 0.1), (0.005, 3.0)):
        t, x, v = sine(amp, freq, cycles=3, points_per_cycle=2000)
        x = x + 0.003 + 2e-6 * rng.standard_normal(len(t))  # offset + 2 um noise (chatters at reversals)
        v_noisy = v + 0.01 * amp * 2 * np.pi * freq * rng.standard_normal(len(t))
        state = kernels.make_state("spencer-scaled")
        base = SPENCER_SCALED_STATE.AMP_X  # the tracker's slots in spencer-scaled's state
        reversals = 0
        for i in range(len(t)):
            before = state[base + kernels.TRACK.DIRECTION]
            kernels.track_amplitudes(state, base, x[i], v_noisy[i])
            after = state[base + kernels.TRACK.DIRECTION]
            reversals += before != 0.0 and np.sign(after) != np.sign(before)
        assert reversals == 6  # 3 cycles from mid-stroke: 6 reversals, no extra ones from the noise
        assert state[base + kernels.TRACK.AMP_X] == pytest.approx(amp, rel=2e-3)
        assert state[base + kernels.TRACK.AMP_V] == pytest.approx(amp * 2 * np.pi * freq, rel=0.04)
