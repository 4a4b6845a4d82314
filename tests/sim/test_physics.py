"""Simulated rig physics: damper characteristic, hysteresis, temperature, actuator and amplifier limits."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pzdrig.rig.sim.actuator import ActuatorParams
from pzdrig.rig.sim.damper import DamperParams, equivalent_damping_true, steady_cycle
from pzdrig.rig.sim.plant import SR_F, SR_T, SR_V, SR_X, Plant, PlantParams

AMPLITUDE_M = 0.022
VOLTAGES_V = (-20.0, 10.0, 40.0, 70.0, 100.0, 125.0, 150.0)


def test_equivalent_damping_rises_monotonically_and_spans_c_min_to_c_max():
    c = [equivalent_damping_true(v, AMPLITUDE_M, 1.0) for v in VOLTAGES_V]
    assert all(b > a * 1.05 for a, b in zip(c, c[1:], strict=False)), c
    assert c[0] == pytest.approx(750.0, rel=0.10)
    assert c[-1] == pytest.approx(45_000.0, rel=0.10)


def test_force_displacement_loop_has_hysteresis_from_compressibility():
    cycle = steady_cycle(150.0, AMPLITUDE_M, 1.0)
    # loop area equals the dissipated energy and is of the viscous order pi*c*omega*A^2
    area = -np.trapezoid(cycle.displacement_m, cycle.force_n)
    assert area == pytest.approx(cycle.energy_j, rel=0.02)
    assert cycle.energy_j > 0.5 * math.pi * 45_000 * 2 * math.pi * AMPLITUDE_M**2

    def force_at_turnarounds(damper: DamperParams) -> float:
        c = steady_cycle(150.0, AMPLITUDE_M, 1.0, damper=damper)
        top = np.argmax(c.displacement_m)
        bottom = np.argmin(c.displacement_m)
        return c.force_n[top] - c.force_n[bottom]

    soft = force_at_turnarounds(DamperParams())
    stiff = force_at_turnarounds(dataclasses.replace(DamperParams(), bulk_modulus_pa=1e12))
    # at zero velocity a purely viscous valve carries no force; the compressible oil still does
    assert abs(soft - stiff) > 100.0, (soft, stiff)
    peak = np.max(np.abs(cycle.force_n))
    assert abs(soft) > 0.02 * peak


def test_piezo_hysteresis_makes_damping_path_dependent():
    ascending = equivalent_damping_true(75.0, AMPLITUDE_M, 1.0)
    descending = equivalent_damping_true(75.0, AMPLITUDE_M, 1.0, voltage_path_v=(150.0,))
    assert descending > 1.1 * ascending  # coming down from 150 V the stack stays longer: smaller gap


def test_hotter_oil_gives_less_damping():
    c = [equivalent_damping_true(75.0, AMPLITUDE_M, 1.0, temperature_c=t) for t in (20.0, 40.0, 60.0)]
    assert c[0] > c[1] > c[2]
    # mostly laminar at this gap: close to the viscosity ratio exp(-0.03 * 20) = 0.55
    assert 0.45 < c[2] / c[1] < 0.85


def _running_plant(
    voltage_v: float, amplitude_m: float, frequency_hz: float, params: PlantParams | None = None
) -> Plant:
    plant = Plant(params)
    with plant.lock:
        plant.set_enabled(True)
        plant.set_sampling(5000.0)
        plant.set_amplifier(voltage_v, 10_000.0)
        plant.start_sine(amplitude_m, frequency_hz, 0.0, 0, 0.02)
    return plant


def test_self_heating_balances_the_dissipated_energy():
    plant = _running_plant(150.0, AMPLITUDE_M, 1.0)
    t0 = plant.truth()["damper_temperature_c"]
    plant.advance_to(5.0)
    from pzdrig.rig.sim.damper import DS_E

    dissipated = plant.ds[DS_E]
    t1 = plant.truth()["damper_temperature_c"]
    p = plant.params.damper
    stored = p.heat_capacity_j_k * (t1 - t0)
    lost_max = p.heat_transfer_w_k * 5.0 * (t1 - p.ambient_temperature_c)
    assert dissipated > 1000.0
    assert stored <= dissipated <= stored + lost_max + 1e-6


def test_actuator_tracks_with_lag_and_respects_velocity_and_force_limits():
    plant = _running_plant(0.0, 0.010, 5.0)
    s = plant.advance_to(2.0)[-5000:]
    ref = 0.010 * np.sin(2 * np.pi * 5.0 * (s[:, SR_T] - s[0, SR_T]))
    lag = np.angle(np.sum(s[:, SR_X] * np.exp(-2j * np.pi * 5.0 * s[:, SR_T])))
    lag_ref = np.angle(np.sum(ref * np.exp(-2j * np.pi * 5.0 * s[:, SR_T])))
    assert 0.0 < (lag_ref - lag) % (2 * np.pi) < 0.5  # the servo lags its reference

    act = dataclasses.replace(ActuatorParams(), velocity_limit_m_s=0.1)
    plant = _running_plant(0.0, 0.020, 2.0, PlantParams(actuator=act))  # needs 0.25 m/s
    s = plant.advance_to(2.0)
    assert np.max(np.abs(s[:, SR_V])) <= 0.1 + 1e-9
    assert np.max(np.abs(s[:, SR_V])) > 0.099

    plant = _running_plant(150.0, AMPLITUDE_M, 1.0)
    with plant.lock:
        plant.set_supply_target(20e5)  # 20 bar: at most 1.2e-3 m^2 * 20e5 Pa = 2.4 kN
    plant.advance_to(1.0)
    s = plant.advance_to(3.0)
    # load-cell force = actuator force (<= 2.4 kN) minus the moving mass's inertia; unlimited it is ~8 kN
    assert np.max(np.abs(s[:, SR_F])) <= 2400.0 * 1.15
    assert abs(plant.truth()["actuator_force_n"]) <= 2400.0 + 1e-6
    assert np.ptp(s[:, SR_X]) < 2 * AMPLITUDE_M * 0.8  # cannot follow the reference any more


def test_amplifier_slew_rate_and_current_limit():
    plant = Plant()
    with plant.lock:
        plant.set_amplifier(100.0, 1000.0)
    plant.advance_to(0.05)
    assert plant.truth()["amplifier_voltage_v"] == pytest.approx(50.0, abs=1.0)
    assert plant.truth()["amplifier_slewing"]
    plant.advance_to(0.2)
    assert plant.truth()["amplifier_voltage_v"] == pytest.approx(100.0, abs=0.01)

    with plant.lock:
        plant.set_amplifier(-20.0, 100_000.0)  # faster than 0.25 A into 7 uF allows
    plant.advance_to(0.201)
    truth = plant.truth()
    rate = 0.25 / 7.0e-6
    assert truth["amplifier_current_limited"]
    assert truth["amplifier_current_a"] == pytest.approx(-0.25, rel=0.01)
    assert truth["amplifier_voltage_v"] == pytest.approx(100.0 - rate * 0.001, abs=1.0)


@pytest.mark.parametrize(
    ("voltage_v", "frequency_hz", "amplitude_m"),
    [(-20.0, 1.0, 0.022), (150.0, 1.0, 0.022), (100.0, 2.0, 0.010)],
)
def test_measured_loops_of_the_running_rig_agree_with_the_truth(voltage_v, frequency_hz, amplitude_m):
    """Actuator-driven plant + sensors (noise, offset, quantisation) vs equivalent_damping_true at the mean oil temperature."""
    from pzdrig.rig.sim.plant import SR_TEMP
    from pzdrig.rig.sim.sensors import SensorModel

    plant = _running_plant(voltage_v, amplitude_m, frequency_hz)
    plant.advance_to(2.0 / frequency_hz)
    s = plant.advance_to(5.0 / frequency_hz)  # 3 steady cycles
    m, _ = SensorModel(seed=1).measure(s[:, SR_X], s[:, SR_V], s[:, SR_F])
    x, f = m["displacement"], m["force"]
    energy_per_cycle = np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(x)) / 3
    amplitude = np.ptp(x) / 2
    c_measured = energy_per_cycle / (np.pi * 2 * np.pi * frequency_hz * amplitude**2)
    c_true = equivalent_damping_true(
        voltage_v, amplitude_m, frequency_hz, temperature_c=float(s[:, SR_TEMP].mean())
    )
    assert c_measured == pytest.approx(c_true, rel=0.02)


def test_sensors_add_offset_noise_and_dbc_quantisation():
    from pzdrig.rig.sim.sensors import SensorModel, SensorParams

    p = SensorParams()
    n = 20_000
    m, _ = SensorModel(seed=2).measure(np.full(n, 0.01), np.zeros(n), np.full(n, 1000.0))
    x, f = m["displacement"], m["force"]
    assert np.allclose(np.round(x / 1e-5) * 1e-5, x) and np.allclose(np.round(f), f)  # 0.01 mm, 1 N steps
    assert np.mean(x) == pytest.approx(0.01 + p.displacement_offset_m, abs=5e-7)
    assert np.mean(f) == pytest.approx(1000.0 + p.force_offset_n, abs=0.2)
    assert np.std(f) == pytest.approx(np.hypot(p.force_noise_n, 1 / np.sqrt(12)), rel=0.05)


def test_stack_follows_voltage_with_a_lag_of_a_few_ms():
    plant = Plant()
    with plant.lock:
        plant.set_amplifier(100.0, 100_000.0)  # current-limited: 100 V in 2.8 ms
    ext = []
    for k in range(1, 41):
        plant.advance_to(k * 0.0005)
        ext.append(plant.truth()["stack_extension_m"])
    ext = np.array(ext)
    final = ext[-1]
    t63 = (np.argmax(ext > 0.63 * final) + 1) * 0.0005
    assert 0.003 < t63 < 0.010  # slew (2.8 ms to 100 V) plus the 3 ms mechanical lag
    assert final == pytest.approx(plant.params.piezo.strain_coefficient_m_per_v * 100.0, rel=0.25)
