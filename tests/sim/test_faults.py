"""Each injected fault has its documented effect on the wire (in-process sim, virtual bus, pzdsim://)."""

from __future__ import annotations

import time

import numpy as np
import pytest
import serial
from sim_helpers import counters, of


@pytest.fixture
def running(sim, host):
    host.start_heartbeat()
    host.enable_and_run(rate_hz=2000)
    host.collect(0.3)
    return sim, host


def test_unknown_fault_or_parameter_is_refused_by_name(sim):
    with pytest.raises(ValueError, match="unknown fault 'melt'"):
        sim.faults.set("melt")
    with pytest.raises(ValueError, match="no parameter"):
        sim.faults.set("drop_frames", ratio=0.5)
    with pytest.raises(ValueError, match="rate=2"):
        sim.faults.set("drop_frames", rate=2)


def test_drop_and_duplicate_frames(running):
    sim, host = running
    sim.faults.set("drop_frames", rate=0.2)
    d = np.diff(counters(host.collect(0.5))) % 65536
    assert np.any(d > 1) and np.all(d >= 1)  # gaps, no repeats
    assert 0.1 < 1 - len(d) / np.sum(d) < 0.3
    sim.faults.clear("drop_frames")
    sim.faults.set("duplicate_frames", rate=0.2)
    host.drain()
    d = np.diff(counters(host.collect(0.5))) % 65536
    assert np.any(d == 0) and np.all(d <= 1)  # repeats, no gaps


def test_stalled_feedback_stops_samples_but_not_status(running):
    sim, host = running
    before = counters(host.collect(0.1))[-1]
    sim.faults.set("stall_feedback")
    host.drain()
    frames = host.collect(0.3)
    assert not of(frames, "SAMPLE") and len(of(frames, "RIG_STATUS")) >= 4
    sim.faults.clear("stall_feedback")
    after = counters(host.collect(0.1))[0]
    assert (after - before) % 65536 > 0.8 * 0.3 * 2000  # the sample clock kept running: a counter gap


def test_error_frames_and_bus_off(running):
    sim, host = running
    sim.faults.set("error_frames", rate_hz=50)
    frames = host.collect(0.4)
    assert len(of(frames, "ERROR_FRAME")) >= 10
    assert of(frames, "SAMPLE")
    sim.faults.clear("error_frames")
    sim.faults.set("bus_off")
    host.drain()
    time.sleep(0.02)
    host.drain()
    frames = host.collect(0.3)
    assert [f.name for f in frames] == []  # silent: a bus-off controller sends nothing
    sim.faults.clear("bus_off")
    # it heard no heartbeats while bus-off: the watchdog tripped; the FAULT frame comes after recovery
    fault = of(host.collect(0.3, until=lambda f: f.name == "FAULT"), "FAULT")
    assert fault and fault[0].signals["fault_code"] == "HEARTBEAT_LOST"
    status = of(host.collect(0.2), "RIG_STATUS")[-1].signals
    assert status["rig_state"] == "FAULT" and status["fault_bits"] & (1 << 1)


def test_sensor_spike_and_dropout(running):
    sim, host = running
    host.drain()
    sim.faults.set("sensor_spike", channel="force", value=5000.0, samples=3)
    force = np.array([f.signals["force_n"] for f in of(host.collect(0.3), "SAMPLE")])
    # the damper force at 0 V is a few hundred N: exactly 3 samples stand 5 kN above it
    assert np.sum(force - np.median(force) > 4000) == 3
    sim.faults.set("sensor_dropout", channel="displacement")
    host.drain()
    time.sleep(0.02)  # frames the sim had produced before the fault was set may still be on their way
    host.drain()
    x = np.array([f.signals["displacement_mm"] for f in of(host.collect(0.3), "SAMPLE")])
    assert np.ptp(x) == 0.0  # frozen although the actuator moves
    assert abs(sim.truth()["velocity_m_s"]) > 0.01


def test_amplifier_disconnect_goes_silent_and_discharges(sim):
    port = serial.serial_for_url(sim.amplifier_url, timeout=0.2)
    for cmd in (b"VOLT 100\n", b"OUTP ON\n"):
        port.write(cmd)
        assert port.readline() == b"OK\n"
    time.sleep(0.05)
    assert sim.truth()["amplifier_voltage_v"] == pytest.approx(100.0, abs=0.1)
    sim.faults.set("amplifier_disconnect")
    port.write(b"*IDN?\n")
    assert port.readline() == b""  # no reply within the timeout
    time.sleep(0.05)
    assert abs(sim.truth()["amplifier_voltage_v"]) < 0.01
    sim.faults.clear("amplifier_disconnect")
    port.write(b"OUTP?\n")
    assert port.readline() == b"0\n"  # back, but off
    port.close()


def test_supply_pressure_loss_faults_and_holds(running):
    sim, host = running
    sim.faults.set("supply_pressure_loss", pressure_pa=10e5)
    fault = of(host.collect(0.5, until=lambda f: f.name == "FAULT"), "FAULT")[0].signals
    assert fault["fault_code"] == "SUPPLY_PRESSURE_LOST" and fault["fault_action"] == "HOLD"
    assert fault["fault_value"] < 150.0  # bar
    time.sleep(0.2)
    status = of(host.collect(0.2), "RIG_STATUS")[-1].signals
    assert status["rig_state"] == "FAULT" and status["supply_pressure_bar"] < 50
    assert abs(sim.truth()["velocity_m_s"]) < 0.01
