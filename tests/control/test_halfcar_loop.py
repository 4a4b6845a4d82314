"""Half-car loop physics, road inputs and the damper-in-the-loop path."""

from __future__ import annotations

import numpy as np
import pytest
from pzdrig.control import excitation
from pzdrig.control.damper import damper_from_controller_model, ideal_damper
from pzdrig.control.halfcar import HalfCarParams
from pzdrig.control.metrics import compute_metrics
from pzdrig.control.reference_model import sim_pzd_reference_model
from pzdrig.control.scenarios import get_scenario
from pzdrig.control.simulate import LawSpec, simulate


def _linear_acc_k_amplitude(p: HalfCarParams, c: float, zeta0: float, f: float, wavelength: float) -> float:
    """Steady-state |a_K| of the linear plate with dampers c, from its complex frequency response."""
    w = 2 * np.pi * f
    x = p.leg_x_m
    k = np.array([p.k1_n_m, p.k2_n_m])
    zeta = zeta0 * np.exp(1j * np.array([0.0, 2 * np.pi * p.wheelbase_m / wavelength]))
    leg = k + 1j * w * c  # leg impedance
    a = np.array([[leg.sum(), (leg * x).sum()], [(leg * x).sum(), (leg * x * x).sum()]])
    a = a - w**2 * np.diag([p.mass_kg, p.pitch_inertia_kg_m2])
    rhs = np.array([(leg * zeta).sum(), (leg * x * zeta).sum()])
    z, phi = np.linalg.solve(a, rhs)
    return float(abs(-(w**2) * (z + p.x_k_m * phi)))


@pytest.mark.parametrize("inertia", [2000.0, 3072.0])
def test_passive_loop_matches_linear_frequency_response(inertia: float) -> None:
    p = HalfCarParams(pitch_inertia_kg_m2=inertia)
    exact = _linear_acc_k_amplitude(p, 2500.0, 0.01, 2.25, 9.0)
    errors = []
    for dt in (1e-3, 1e-4):  # the leg force is held over a step (sampled controller): error ~ dt
        road = excitation.kinematic(0.01, 2.25, 9.0, p.wheelbase_m, 20.0, dt)
        r = simulate(p, road, LawSpec.named("passive", c_passive_n_s_m=2500.0))
        errors.append(abs(np.abs(r.acc_k_m_s2[r.time_s > 15.0]).max() / exact - 1.0))
    assert errors[0] < 6e-3
    assert errors[1] < 6e-4
    assert errors[1] < errors[0] / 5


def test_loop_records_consistent_signals() -> None:
    p = HalfCarParams()
    road = excitation.kinematic(0.01, 2.25, 12.0, p.wheelbase_m, 5.0, 1e-3)
    r = simulate(p, road, LawSpec.named("comfort"))
    c = r.damping_cmd_n_s_m
    assert np.all((c >= 750.0) & (c <= 45000.0))
    np.testing.assert_allclose(r.damper_force_n, c * r.rel_velocity_m_s)
    np.testing.assert_allclose(r.spring_force_n, 47500.0 * r.travel_m)
    acc = (r.spring_force_n + r.damper_force_n) @ p.d_vector
    np.testing.assert_allclose(r.acc_k_m_s2, acc, atol=1e-9)
    # the comfort law can never do worse at any instant than fixed c_min or c_max on the same state
    for c_fixed in (750.0, 45000.0):
        alt = (r.spring_force_n + c_fixed * r.rel_velocity_m_s) @ p.d_vector
        assert np.all(np.abs(r.acc_k_m_s2) <= np.abs(alt) + 1e-9)


def test_every_law_runs_and_semi_active_laws_stay_in_range() -> None:
    sc = get_scenario("iso8608-c").with_(duration_s=8.0, settle_s=1.0)
    road = sc.road_input()
    for name in ("comfort", "wheel-force", "skyhook", "skyhook-onoff", "groundhook", "groundhook-onoff"):
        r = simulate(sc.params, road, LawSpec.named(name))
        c = r.damping_cmd_n_s_m
        assert np.all((c >= 750.0) & (c <= 45000.0)), name
        assert np.all(np.isfinite(r.acc_k_m_s2)), name
    wheel = compute_metrics(simulate(sc.params, road, LawSpec.named("wheel-force")), 1.0)
    comfort = compute_metrics(simulate(sc.params, road, LawSpec.named("comfort")), 1.0)
    assert wheel["wheel_force_indicator_w"] < comfort["wheel_force_indicator_w"]
    assert comfort["acc_k_wk_rms_m_s2"] < wheel["acc_k_wk_rms_m_s2"]


def test_iso8608_road_has_the_class_variance_and_a_wheelbase_delay() -> None:
    speed, dt = 20.0, 1e-3
    road = excitation.iso8608("D", speed, 3.2, 60.0, dt, seed=3)
    gd0 = excitation.ISO8608_GD_N0_M3["D"]
    expected_var = gd0 * 0.1**2 * (1 / 0.011 - 1 / 2.83)  # integral of G_d(n) over the band
    assert road.zeta_m[:, 0].var() == pytest.approx(expected_var, rel=0.15)
    lag = int(round(3.2 / speed / (dt / 2)))
    np.testing.assert_allclose(road.zeta_m[lag:, 1], road.zeta_m[:-lag, 0], atol=1e-9)
    with pytest.raises(ValueError, match="road_class"):
        excitation.iso8608("Z", speed, 3.2, 1.0, dt)


def test_bad_parameters_name_the_field() -> None:
    with pytest.raises(ValueError, match="pitch_inertia_kg_m2"):
        HalfCarParams(pitch_inertia_kg_m2=-1.0)
    with pytest.raises(ValueError, match="x_k_m"):
        HalfCarParams(x_k_m=2.0)
    with pytest.raises(ValueError, match="alpha"):
        LawSpec.named("blend", alpha=1.5)
    with pytest.raises(ValueError, match="c_min_n_s_m"):
        ideal_damper(5000.0, 1000.0)


@pytest.fixture(scope="module")
def reference_models():
    return {lag: sim_pzd_reference_model(lag) for lag in (0.0, 0.01)}


def test_model_in_the_loop_without_lag_reproduces_the_ideal_damper(reference_models) -> None:
    model = reference_models[0.0]
    damper = damper_from_controller_model(model, "reference")
    assert damper.c_min_n_s_m == pytest.approx(750.0, rel=1e-3)
    assert damper.c_max_n_s_m == pytest.approx(45000.0, rel=2e-3)
    sc = get_scenario("iso8608-c").with_(duration_s=10.0, settle_s=1.0)
    road = sc.road_input()
    ideal = simulate(sc.params, road, sc.controlled, ideal_damper(damper.c_min_n_s_m, damper.c_max_n_s_m))
    model_run = simulate(sc.params, road, sc.controlled, damper)
    # voltages are the model's inverse map of the requested damping
    u = model_run.damper_input
    assert np.all((u >= -20.0 - 1e-9) & (u <= 150.0 + 1e-9))
    np.testing.assert_allclose(
        [model.input_for_damping(c) for c in model_run.damping_cmd_n_s_m[100:110, 0]],
        u[100:110, 0],
        rtol=1e-9,
    )
    a_i, a_m = ideal.acc_k_m_s2[1000:], model_run.acc_k_m_s2[1000:]
    assert np.sqrt(np.mean((a_i - a_m) ** 2)) < 1e-3 * np.sqrt(np.mean(a_i**2)) + 1e-6


def test_input_lag_costs_comfort(reference_models) -> None:
    sc = get_scenario("iso8608-c").with_(duration_s=20.0, settle_s=2.0)
    road = sc.road_input()
    fast = compute_metrics(
        simulate(sc.params, road, sc.controlled, damper_from_controller_model(reference_models[0.0])), 2.0
    )
    slow = compute_metrics(
        simulate(sc.params, road, sc.controlled, damper_from_controller_model(reference_models[0.01])), 2.0
    )
    assert slow["acc_k_wk_rms_m_s2"] > 1.1 * fast["acc_k_wk_rms_m_s2"]


def test_simulated_pzd_physics_in_the_loop(reference_models) -> None:
    from pzdrig.control.damper import sim_pzd_damper

    truth = sim_pzd_damper(damper_from_controller_model(reference_models[0.0], "reference"))
    sc = get_scenario("seed-fig6").with_(duration_s=8.0, settle_s=4.0)
    road = sc.road_input()
    # a fixed voltage through the true physics behaves like the c it maps to (c_eq differs a little
    # from the 1 Hz / 22 mm map at 2.25 Hz): the wiring and the force sign are right
    passive = LawSpec.named("passive", c_passive_n_s_m=2500.0)
    wk_ideal = compute_metrics(simulate(sc.params, road, passive), 4.0)["acc_k_wk_rms_m_s2"]
    r_truth = simulate(sc.params, road, passive, truth)
    assert compute_metrics(r_truth, 4.0)["acc_k_wk_rms_m_s2"] == pytest.approx(wk_ideal, rel=0.1)
    # the controlled loop runs, the amplifier output stays in the stack's range
    r = simulate(sc.params, road, sc.controlled, truth)
    m = compute_metrics(r, 4.0)
    assert m["stable"]
    assert r.damper_input.min() >= -20.0 - 1e-6 and r.damper_input.max() <= 150.0 + 1e-6
    assert r.damper_input.max() > 140.0 and r.damper_input.min() < -15.0
