"""Back-to-back: the Rig facade against the in-process simulated rig (virtual bus + pzdsim:// port).

Each injected fault must end in its documented host reaction (rig/README.md, rig/interlocks.py):
a recorded Fault whose reason names value and limit, the actuator no longer running a sine (and
eventually still), the amplifier at 0 V with its output off.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from pzdrig.rig.config import RigLimits
from pzdrig.rig.rig import Rig
from rig_helpers import wait_until

sim_module = pytest.importorskip("pzdrig.rig.sim.simulated_rig", reason="rig.sim not available")

SAMPLE_RATE_HZ = 2000
# The sim shares this process (and a loaded 2-core machine): tolerate scheduling stalls up to 0.5 s
TOLERANT = {"stale_sample_min_s": 0.5, "status_timeout_s": 0.5}



@pytest.fixture
def sim():
    s = sim_module.SimulatedRig(seed=3).start()
    yield s
    s.stop()


def make_rig(sim, **limits) -> Rig:
    rig = Rig.from_config(sim.rig_config(sample_rate_hz=SAMPLE_RATE_HZ, limits=RigLimits(**{**TOLERANT, **limits})))
    rig.connect()
    return rig


@pytest.fixture
def running(sim):
    """Rig connected, hydraulics on, 60 V on the stack, 5 mm / 2 Hz sine running."""
    rig = make_rig(sim, supply_pressure_min_pa=150e5)
    samples = []
    rig.add_sample_listener(samples.append)
    rig.enable_hydraulics()
    wait_until(lambda: rig.status().state == "ENABLED_HOLD", what="ENABLED_HOLD")
    rig.set_voltage(60.0)
    rig.wait_voltage_settled(0.5, 2.0)
    rig.start_sine(0.005, 2.0)
    wait_until(lambda: rig.status().state == "RUNNING", what="RUNNING")
    time.sleep(0.1)
    assert rig.faults == [], rig.faults
    yield rig, samples
    rig.close()


def assert_safe(sim, rig, timeout_s: float = 3.0) -> None:
    """Sine no longer commanded, actuator still, amplifier discharged with the output off."""
    wait_until(lambda: sim.truth()["mode"] != 1, timeout_s, "sine stopped")
    wait_until(lambda: abs(sim.truth()["velocity_m_s"]) < 2e-3 and abs(sim.truth()["reference_m"]) < 6e-3,
               timeout_s, "actuator still")
    wait_until(lambda: not sim.amplifier.output_on and abs(sim.truth()["amplifier_voltage_v"]) < 0.5,
               timeout_s, "amplifier at 0 V and off")


def fault(rig, code: str, timeout_s: float = 3.0):
    wait_until(lambda: any(f.code == code for f in rig.faults), timeout_s, f"fault {code}")
    return next(f for f in rig.faults if f.code == code)


def test_enable_sine_samples_hold_ramp(sim):
    rig = make_rig(sim)
    try:
        samples = []
        rig.add_sample_listener(samples.append)
        rig.enable_hydraulics()
        wait_until(lambda: rig.status().state == "ENABLED_HOLD")
        assert rig.status().supply_pressure_pa == pytest.approx(210e5, rel=0.05)
        rig.set_voltage(40.0)
        assert rig.wait_voltage_settled(0.5, 2.0) == pytest.approx(40.0, abs=0.5)
        rig.start_sine(0.008, 2.0)
        wait_until(lambda: rig.status().state == "RUNNING")
        time.sleep(1.2)
        window = samples[-SAMPLE_RATE_HZ:]  # the last second: two full cycles
        x = np.array([s.displacement_m for s in window])
        v = np.array([s.velocity_m_s for s in window])
        counters = np.array([s.counter for s in samples])
        assert np.all(np.diff(counters) % 65536 == 1)
        assert (x.max() - x.min()) / 2 == pytest.approx(0.008, rel=0.1)  # SI: metres
        assert np.abs(v).max() == pytest.approx(2 * np.pi * 2.0 * 0.008, rel=0.15)  # m/s
        assert np.ptp([s.force_n for s in window]) > 50.0  # the damper pushes back
        rig.hold()
        wait_until(lambda: rig.status().state == "ENABLED_HOLD")
        time.sleep(0.15)
        still = np.array([s.displacement_m for s in samples[-100:]])
        assert np.ptp(still) < 1e-4
        rig.ramp_to_neutral()
        wait_until(lambda: abs(sim.truth()["displacement_m"]) < 2e-4 and rig.status().state == "ENABLED_HOLD",
                   timeout_s=3.0)
        assert rig.faults == []
        assert rig.interlocks.frames_missing == 0
    finally:
        rig.close()
    assert not sim.amplifier.output_on


def test_dropped_frames_counter_gap(sim, running):
    rig, _ = running
    sim.faults.set("drop_frames", rate=0.2)
    f = fault(rig, "COUNTER_GAP")
    assert "missing (limit 0)" in f.reason and f.value >= 1
    sim.faults.clear()
    assert_safe(sim, rig)


def test_duplicated_frames(sim, running):
    rig, samples = running
    sim.faults.set("duplicate_frames", rate=0.2)
    f = fault(rig, "COUNTER_DUPLICATE")
    assert "repeated" in f.reason
    sim.faults.clear()
    counters = [s.counter for s in samples]
    assert all((b - a) % 65536 != 0 for a, b in zip(counters, counters[1:], strict=False))  # duplicates discarded
    assert_safe(sim, rig)


def test_stalled_feedback(sim, running):
    rig, _ = running
    sim.faults.set("stall_feedback")
    f = fault(rig, "STALE_FEEDBACK")
    assert "no SAMPLE for" in f.reason and "limit" in f.reason
    sim.faults.clear()
    assert_safe(sim, rig)
    assert sim.firmware.fault_log[0][1] == 7  # the rig saw our ESTOP


def test_error_frames(sim, running):
    rig, _ = running
    sim.faults.set("error_frames", rate_hz=50.0)
    f = fault(rig, "BUS_ERROR")
    assert "error frame" in f.reason
    sim.faults.clear()
    assert_safe(sim, rig)


def test_bus_off_rig_stops_on_its_own_heartbeat_watchdog(sim, running):
    rig, _ = running
    sim.faults.set("bus_off")
    fault(rig, "BUS_ERROR")
    stale = fault(rig, "STALE_FEEDBACK")
    assert "no SAMPLE" in stale.reason or "no RIG_STATUS" in stale.reason
    # our ESTOP cannot reach a bus-off controller: its own heartbeat watchdog stops the actuator
    wait_until(lambda: sim.truth()["mode"] != 1, 1.0, "rig stopped by itself")
    assert any(code == 1 for _, code, _, _ in sim.firmware.fault_log)  # HEARTBEAT_LOST
    sim.faults.clear()
    assert_safe(sim, rig)


def test_force_sensor_spike(sim, running):
    rig, _ = running
    sim.faults.set("sensor_spike", channel="force", value=8000.0)
    f = fault(rig, "SENSOR_SPIKE")
    assert "force jumped by" in f.reason and "force_jump_limit = 5000.00 N" in f.reason
    assert_safe(sim, rig)


def test_large_spike_trips_force_limit(sim, running):
    rig, _ = running
    sim.faults.set("sensor_spike", channel="force", value=30_000.0)
    f = fault(rig, "FORCE_LIMIT")
    assert "exceeds force_limit_n = ±20000 N" in f.reason
    assert_safe(sim, rig)


def test_sensor_dropout_frozen_channel(sim, running):
    rig, _ = running
    sim.faults.set("sensor_dropout", channel="displacement")
    f = fault(rig, "SENSOR_FROZEN")
    assert "displacement stuck at" in f.reason and "frozen_sensor_samples = 200" in f.reason
    sim.faults.clear()
    assert_safe(sim, rig)


def test_amplifier_disconnect(sim, running):
    rig, _ = running
    sim.faults.set("amplifier_disconnect")
    f = fault(rig, "AMPLIFIER_LOST")
    assert "no reply line" in f.reason
    assert_safe(sim, rig)
    sim.faults.clear()
    rig.reset_faults()  # reopens the port and clears the latches
    assert rig.faults == [] and rig.measured_voltage_v() == pytest.approx(0.0, abs=0.5)


def test_supply_pressure_loss(sim, running):
    rig, _ = running
    sim.faults.set("supply_pressure_loss", pressure_pa=10e5)
    rig_fault = fault(rig, "SUPPLY_PRESSURE_LOST")
    assert rig_fault.source == "rig" and "HOLD" in rig_fault.reason
    wait_until(lambda: not sim.amplifier.output_on, 2.0, "amplifier off")
    assert_safe(sim, rig)


def test_estop_reaches_the_rig_and_recovers(sim, running):
    rig, _ = running
    rig.estop("test button")
    assert_safe(sim, rig)
    assert [f.code for f in rig.faults][:1] == ["ESTOP"]
    wait_until(lambda: rig.status().state == "FAULT")
    rig.reset_faults()
    rig.enable_hydraulics()
    wait_until(lambda: rig.status().state == "ENABLED_HOLD" and rig.status().fault_bits == 0)
    rig.start_sine(0.004, 1.0)
    wait_until(lambda: sim.truth()["mode"] == 1)


def test_close_leaves_rig_safe_and_reconnect_works(sim):
    rig = make_rig(sim)
    rig.enable_hydraulics()
    wait_until(lambda: rig.status().state == "ENABLED_HOLD")
    rig.set_voltage(30.0)
    rig.start_sine(0.004, 1.0)
    wait_until(lambda: sim.truth()["mode"] == 1)
    rig.close()
    assert_safe(sim, rig)
    rig.close()  # idempotent
    samples = []
    rig.add_sample_listener(samples.append)
    rig.connect()
    try:
        wait_until(lambda: len(samples) > 100, what="samples after reconnect")
        assert rig.status().age_s < 0.5
    finally:
        rig.close()
