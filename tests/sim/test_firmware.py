"""Simulated rig controller firmware over a python-can virtual bus (in-process)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from pzdrig.rig.protocol.dbc import load_database
from pzdrig.rig.sim.fastframe import FastFrameEncoder
from sim_helpers import counters, of


def test_fast_sample_encoder_matches_cantools():
    msg = load_database().get_message_by_name("SAMPLE")
    rng = np.random.default_rng(0)
    cols = {
        "sample_counter": rng.integers(0, 65536, 200),
        "displacement_mm": rng.uniform(-327, 327, 200),
        "velocity_mm_s": rng.uniform(-3276, 3276, 200),
        "force_n": rng.uniform(-32767, 32767, 200).round(),
    }
    packed = FastFrameEncoder(msg).encode(**cols)
    for i in range(200):
        row = {k: float(v[i]) for k, v in cols.items()}
        assert bytes(packed[i]) == msg.encode(row)


def test_samples_at_configured_rate_without_gaps_and_status_at_20_hz(host):
    host.start_heartbeat()
    host.enable_and_run(rate_hz=5000)
    host.collect(0.2)
    frames = host.collect(2.0)
    samples = of(frames, "SAMPLE")
    c = counters(frames)
    assert np.all(np.diff(c) % 65536 == 1), "counter gap or repeat"
    t = np.array([f.time_s for f in samples])
    # the mean rate equals the configured rate: slope of the counter over the frame times
    assert np.polyfit(t - t[0], np.arange(len(c)), 1)[0] == pytest.approx(5000.0, rel=0.01)
    status = of(frames, "RIG_STATUS")
    assert np.median(np.diff([f.time_s for f in status])) == pytest.approx(0.050, abs=0.005)  # 20 Hz
    assert status[-1].signals["rig_state"] == "RUNNING"
    assert status[-1].signals["supply_pressure_bar"] == pytest.approx(210.0)
    x = np.array([f.signals["displacement_mm"] for f in samples])
    assert np.ptp(x) > 30.0  # the 22 mm sine is on the wire (in mm)


def test_sample_counter_wraps_at_65536(sim, host):
    host.start_heartbeat()
    sim.firmware.sample_counter = 65530
    host.send("SAMPLE_CONFIG", sample_rate_hz=5000, stream_enable=1, monitor_enable=0)
    c = counters(host.collect(0.3))
    assert 65535 in c and 0 in c
    assert np.all(np.diff(c) % 65536 == 1)


def test_heartbeat_watchdog_ramps_to_neutral_with_fault_frame(sim, host):
    host.start_heartbeat()
    host.enable_and_run(rate_hz=1000)
    host.collect(0.5)
    last_hb = host.stop_heartbeat()
    frames = host.collect(0.5, until=lambda f: f.name == "FAULT")
    fault = of(frames, "FAULT")
    assert fault, "no FAULT frame after heartbeats stopped"
    assert fault[0].signals["fault_code"] == "HEARTBEAT_LOST"
    assert fault[0].signals["fault_action"] == "RAMP_TO_NEUTRAL"
    assert fault[0].time_s - last_hb <= 0.100 + 0.020
    status = of(host.collect(0.2), "RIG_STATUS")
    assert status[-1].signals["rig_state"] == "FAULT"
    assert status[-1].signals["fault_bits"] & (1 << 1)
    truth = sim.truth()
    assert truth["mode"] == 2  # ramping to neutral
    assert abs(truth["velocity_m_s"]) <= sim.params.actuator.neutral_ramp_velocity_m_s * 1.5


def test_estop_latches_until_hydraulics_cycle(sim, host):
    host.start_heartbeat()
    host.enable_and_run(rate_hz=500)
    host.collect(0.3)
    host.send("ESTOP", estop_magic=0xA5, estop_source=0)
    fault = of(host.collect(0.3, until=lambda f: f.name == "FAULT"), "FAULT")
    assert fault[0].signals["fault_code"] == "ESTOP"
    # refused while latched
    host.send("WAVEFORM_CMD", waveform_mode=1, amplitude_mm=5, frequency_hz=1, offset_mm=0, cycles=0)
    fault = of(host.collect(0.3, until=lambda f: f.name == "FAULT"), "FAULT")
    assert fault[0].signals["fault_code"] == "COMMAND_INVALID"
    host.send("HYDRAULICS_CMD", hydraulics_enable=1, hydraulics_key=0x5A)  # enable alone does not clear
    assert of(host.collect(0.15), "RIG_STATUS")[-1].signals["rig_state"] == "FAULT"
    host.send("HYDRAULICS_CMD", hydraulics_enable=0, hydraulics_key=0)
    host.send("HYDRAULICS_CMD", hydraulics_enable=1, hydraulics_key=0x5A)
    status = of(host.collect(0.15), "RIG_STATUS")[-1].signals
    assert status["rig_state"] == "ENABLED_HOLD" and status["fault_bits"] == 0


def test_limits_and_bad_commands_are_refused_with_command_invalid(sim, host):
    host.start_heartbeat()
    host.send("HYDRAULICS_CMD", hydraulics_enable=1, hydraulics_key=0x11)  # wrong key
    f = of(host.collect(0.3, until=lambda f: f.name == "FAULT"), "FAULT")[0].signals
    assert f["fault_code"] == "COMMAND_INVALID" and f["fault_value"] == 0x11
    host.send("HYDRAULICS_CMD", hydraulics_enable=1, hydraulics_key=0x5A)
    host.send(
        "LIMIT_CONFIG",
        stroke_limit_mm=10,
        force_limit_n=20000,
        velocity_limit_mm_s=1000,
        temperature_limit_c=80,
    )
    host.send("WAVEFORM_CMD", waveform_mode=1, amplitude_mm=22, frequency_hz=1, offset_mm=0, cycles=0)
    f = of(host.collect(0.3, until=lambda f: f.name == "FAULT"), "FAULT")[0].signals
    assert f["fault_code"] == "COMMAND_INVALID" and f["fault_value"] == pytest.approx(22.0)
    host.send(
        "WAVEFORM_CMD", waveform_mode=1, amplitude_mm=8, frequency_hz=30, offset_mm=0, cycles=0
    )  # 1.5 m/s
    f = of(host.collect(0.3, until=lambda f: f.name == "FAULT"), "FAULT")[0].signals
    assert f["fault_code"] == "COMMAND_INVALID" and f["fault_value"] == pytest.approx(
        2 * np.pi * 30 * 8, rel=1e-3
    )
    assert sim.truth()["rig_state"] == 1  # still enabled/hold: refusals do not latch


def test_finite_cycles_end_in_hold_and_force_limit_trips(sim, host):
    host.start_heartbeat()
    host.enable_and_run(rate_hz=1000, amplitude_mm=5, frequency_hz=4, cycles=3)
    time.sleep(1.2)
    status = of(host.collect(0.2), "RIG_STATUS")[-1].signals
    assert status["rig_state"] == "ENABLED_HOLD" and status["cycles_done"] == 3
    # force limit: 150 V stack, 22 mm at 1 Hz needs ~8 kN; limit 1 kN -> FORCE_LIMIT, hold
    with sim.plant.lock:
        sim.plant.set_amplifier(150.0, 10_000.0)
    host.send(
        "LIMIT_CONFIG",
        stroke_limit_mm=50,
        force_limit_n=1000,
        velocity_limit_mm_s=1000,
        temperature_limit_c=80,
    )
    host.send("WAVEFORM_CMD", waveform_mode=1, amplitude_mm=22, frequency_hz=1, offset_mm=0, cycles=0)
    f = of(host.collect(3.0, until=lambda f: f.name == "FAULT"), "FAULT")[0].signals
    assert f["fault_code"] == "FORCE_LIMIT" and f["fault_action"] == "HOLD" and f["fault_value"] > 1000
    time.sleep(0.2)
    assert abs(sim.truth()["velocity_m_s"]) < 0.005


def test_runtime_limits_trip_on_temperature_velocity_and_stroke(sim, host):
    host.start_heartbeat()
    host.enable_and_run(rate_hz=1000, amplitude_mm=20, frequency_hz=1)
    host.collect(0.5)
    # the running rig moves at up to 126 mm/s: lowering the velocity limit trips it (hold)
    host.send(
        "LIMIT_CONFIG",
        stroke_limit_mm=50,
        force_limit_n=20000,
        velocity_limit_mm_s=50,
        temperature_limit_c=80,
    )
    f = of(host.collect(1.5, until=lambda f: f.name == "FAULT"), "FAULT")[0].signals
    assert f["fault_code"] == "VELOCITY_LIMIT" and f["fault_action"] == "HOLD" and f["fault_value"] > 50
    # a later, different fault still gets its own frame; the oil is at ~40 degC
    host.send(
        "LIMIT_CONFIG",
        stroke_limit_mm=0.01,
        force_limit_n=20000,
        velocity_limit_mm_s=1000,
        temperature_limit_c=30,
    )
    frames = of(host.collect(0.5), "FAULT")
    codes = {str(fr.signals["fault_code"]) for fr in frames}
    assert {"TEMPERATURE_LIMIT", "STROKE_LIMIT"} <= codes
    status = of(host.collect(0.2), "RIG_STATUS")[-1].signals
    assert (
        status["fault_bits"] & (1 << 4)
        and status["fault_bits"] & (1 << 5)
        and status["fault_bits"] & (1 << 2)
    )


def test_firmware_crash_is_recorded_and_the_actuator_ramps_to_neutral(sim, host):
    host.start_heartbeat()
    host.enable_and_run(rate_hz=500, amplitude_mm=20, frequency_hz=1)
    host.collect(0.4)

    def broken(*_args):
        raise RuntimeError("simulated firmware bug")

    sim.firmware._check_watchdog = broken
    time.sleep(0.1)
    assert isinstance(sim.firmware.error, RuntimeError)
    host.drain()
    assert not host.collect(0.2)  # silent: the host sees stale feedback
    truth = sim.truth()
    assert truth["mode"] == 2 and abs(truth["velocity_m_s"]) <= 0.021
