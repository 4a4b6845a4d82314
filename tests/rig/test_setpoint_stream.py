"""Streamed displacement references and the sample monitor: the Rig facade against the in-process
simulated rig on a python-can virtual bus (no mocks: the firmware, the plant and the streamer thread
are the real ones).

A played reference is followed within the servo's lag and every point sent is played; the monitor
carries the amplifier's voltage on the sample clock; a stalled stream, a counter gap and a dead
streamer each end in their recorded fault and a holding (or safe) actuator.
"""

from __future__ import annotations

import ctypes
import math
import time

import numpy as np
import pytest
from pzdrig.rig.config import RigLimits
from pzdrig.rig.rig import Rig
from rig_helpers import wait_until

sim_module = pytest.importorskip("pzdrig.rig.sim.simulated_rig", reason="rig.sim not available")

SAMPLE_RATE_HZ = 1000
TOLERANT = {"stale_sample_min_s": 0.5, "status_timeout_s": 0.5}
SERVO_LAG_S = 2 * 0.8 / (2 * math.pi * 25.0)  # 2·ζ/ω_n of the sim's servo (25 Hz, ζ 0.8): ramp-following lag



@pytest.fixture
def sim():
    s = sim_module.SimulatedRig(seed=4).start()
    yield s
    s.stop()


@pytest.fixture
def rig(sim):
    r = Rig.from_config(sim.rig_config(sample_rate_hz=SAMPLE_RATE_HZ, limits=RigLimits(**TOLERANT)))
    r.connect()
    r.samples = []
    r.add_sample_listener(r.samples.append)
    r.enable_hydraulics()
    wait_until(lambda: r.status().state == "ENABLED_HOLD", what="ENABLED_HOLD")
    yield r
    r.close()


def triangle(duration_s: float, period_s: float, amplitude_m: float, frequency_hz: float) -> np.ndarray:
    t = np.arange(round(duration_s / period_s)) * period_s
    return amplitude_m * (4 * np.abs((t * frequency_hz + 0.25) % 1.0 - 0.5) - 1)  # starts at 0, rising


def band_limited_random(duration_s: float, period_s: float, rms_m: float, band_hz: float, seed: int) -> np.ndarray:
    n = round(duration_s / period_s)
    spectrum = np.fft.rfft(np.random.default_rng(seed).normal(size=n))
    spectrum[np.fft.rfftfreq(n, period_s) > band_hz] = 0.0
    x = np.fft.irfft(spectrum, n)
    x *= rms_m / x.std()
    return x - x[0]


def fault(rig, code: str, timeout_s: float = 3.0):
    wait_until(lambda: any(f.code == code for f in rig.faults), timeout_s, f"fault {code}")
    return next(f for f in rig.faults if f.code == code)


@pytest.mark.parametrize("kind", ["triangle", "random"])
def test_streamed_reference_is_played_point_for_point(rig, sim, kind):
    period_s = 1e-3
    if kind == "triangle":
        points = triangle(2.4, period_s, 0.004, 1.0)  # ±4 mm, 16 mm/s
    else:
        points = band_limited_random(2.4, period_s, 0.002, 5.0, seed=1)
    rig.play_setpoints(points, period_s)
    wait_until(lambda: rig.setpoint_progress().state == "PLAYING", 1.0, "PLAYING")
    wait_until(lambda: rig.setpoint_progress().state == "DONE", 5.0, "DONE")
    progress = rig.setpoint_progress()
    assert progress.points_total == progress.points_sent == progress.points_played == len(points)
    assert progress.point_period_s == period_s
    wait_until(lambda: rig.status().state == "ENABLED_HOLD", 1.0, "ENABLED_HOLD after DONE")
    assert rig.faults == [], rig.faults
    # the monitor's reference is the one sent: it passes through every point (0.01 mm wire quantum)
    samples = [s for s in rig.samples if not math.isnan(s.displacement_setpoint_m)]
    assert len(samples) == len(rig.samples)
    reference = np.array([s.displacement_setpoint_m for s in samples])
    measured = np.array([s.displacement_m for s in samples])
    playing = np.flatnonzero(np.diff(reference) != 0.0)  # the reference moves only while playing
    first, last = playing[0], playing[-1] + 1
    assert last - first == pytest.approx(len(points), abs=0.05 * len(points))  # 1 kHz samples, 1 ms points
    assert np.max(reference[first:last]) == pytest.approx(points.max(), abs=2e-5)
    assert np.min(reference[first:last]) == pytest.approx(points.min(), abs=2e-5)
    # measured follows the reference within the servo's lag (velocity x lag + sensor noise)
    lag_samples = round(SERVO_LAG_S * SAMPLE_RATE_HZ)
    error = measured[first + lag_samples:last] - reference[first:last - lag_samples]
    velocity_max = np.max(np.abs(np.diff(points))) / period_s
    assert np.max(np.abs(error)) < velocity_max * 2e-3 + 1e-4, np.max(np.abs(error))
    # at the end it holds at the last point
    time.sleep(0.2)
    assert sim.truth()["reference_m"] == pytest.approx(round(points[-1], 5), abs=1e-5)
    assert abs(sim.truth()["velocity_m_s"]) < 2e-3


def test_monitor_voltage_follows_a_volt_change_on_the_sample_clock(rig, sim):
    rig.set_voltage(0.0)
    time.sleep(0.1)
    changed = len(rig.samples) - 20  # 20 ms before the command (samples reach the host in ms batches)
    rig.set_voltage(60.0)
    rig.wait_voltage_settled(0.5, 2.0)
    time.sleep(0.05)
    after = rig.samples[changed:]
    voltage = np.array([s.stack_voltage_v for s in after])
    current = np.array([s.stack_current_a for s in after])
    assert np.all(np.isfinite(voltage)) and np.all(np.isfinite(current))
    assert np.all(np.abs(voltage[:10]) < 0.5) and voltage[-1] == pytest.approx(60.0, abs=0.3)
    rising = np.flatnonzero((voltage > 5.0) & (voltage < 55.0))
    # 60 V at the sim amplifier's 10 kV/s slew (7 µF stack, 0.25 A limit): ~6 ms, seen on 1 kHz samples
    assert 2 <= len(rising) <= 15, len(rising)
    assert np.max(current[rising]) > 0.05  # the stack's charging current i = C dV/dt
    counters = np.array([s.counter for s in after])
    assert np.all(np.diff(counters) % 65536 == 1)  # one monitor value per sample, on the sample clock
    assert rig.link_health()["monitor_gaps"] == 0


def test_stalled_stream_times_out_and_the_actuator_holds(rig, sim):
    period_s = 1e-3
    rig.play_setpoints(triangle(20.0, period_s, 0.004, 0.5), period_s)  # 20 000 points: more than the buffer
    wait_until(lambda: rig.setpoint_progress().state == "PLAYING", 1.0, "PLAYING")
    time.sleep(0.3)
    stopped = time.monotonic()
    rig.setpoints.streamer.stop()  # the host stops feeding, sends nothing else
    found = fault(rig, "SETPOINT_TIMEOUT", 3.0)
    # no frame for stream_timeout_ms (250 ms at a 1 ms period) while points are still buffered (the
    # last frame went out at most one 20 ms status period before the stop; generous for a loaded machine)
    assert 0.1 < time.monotonic() - stopped < 2.0
    assert found.source == "rig" and "HOLD" in found.reason
    wait_until(lambda: rig.setpoint_progress().state == "FAULT", 0.5, "setpoint state FAULT")  # next status
    assert sim.truth()["rig_state"] == 4  # FAULT
    wait_until(lambda: abs(sim.truth()["velocity_m_s"]) < 1e-3, 2.0, "actuator still")
    held = sim.truth()["reference_m"]
    time.sleep(0.3)
    truth = sim.truth()
    assert truth["mode"] == 0 and truth["reference_m"] == held  # HOLD: the reference stays where it stopped
    assert truth["displacement_m"] == pytest.approx(held, abs=1e-4)


def test_counter_gap_is_setpoint_gap_and_holds(rig, sim):
    period_s = 1e-3
    rig.play_setpoints(triangle(10.0, period_s, 0.004, 0.5), period_s)
    wait_until(lambda: rig.setpoint_progress().state == "PLAYING", 1.0, "PLAYING")
    streamer = rig.setpoints.streamer
    rig.actuator.send_setpoints((streamer.frames_sent + 10) % 256, [0.0])  # by hand: 10 counters skipped
    found = fault(rig, "SETPOINT_GAP", 2.0)
    assert found.source == "rig" and "HOLD" in found.reason
    wait_until(lambda: sim.truth()["mode"] == 0 and abs(sim.truth()["velocity_m_s"]) < 1e-3, 1.0, "holding")
    wait_until(lambda: not rig.setpoints.streamer.alive, 1.0, "streamer ended")  # it saw the rig's FAULT


def test_streamer_death_is_a_host_fault_and_safe_state(rig, sim):
    period_s = 1e-3
    rig.set_voltage(40.0)
    rig.wait_voltage_settled(0.5, 2.0)
    rig.play_setpoints(triangle(10.0, period_s, 0.004, 0.5), period_s)
    wait_until(lambda: rig.setpoint_progress().state == "PLAYING", 1.0, "PLAYING")
    thread = rig.setpoints.streamer.thread
    # kill the real thread from outside: an exception raised inside it at its next bytecode
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread.ident), ctypes.py_object(SystemExit))
    found = fault(rig, "SETPOINT_STREAM_DEAD", 2.0)
    assert found.source == "host" and "SystemExit" in found.reason and "frames" in found.reason
    wait_until(lambda: sim.truth()["mode"] != 3, 1.0, "STREAM left")  # plant mode 3 = STREAM
    wait_until(lambda: not sim.amplifier.output_on and abs(sim.truth()["amplifier_voltage_v"]) < 0.5, 2.0, "0 V")
    wait_until(lambda: abs(sim.truth()["reference_m"]) < 1e-6, 3.0, "ramped to neutral")


def test_references_beyond_the_limits_are_refused_naming_the_limit(rig):
    with pytest.raises(ValueError, match="stroke_limit_m"):
        rig.play_setpoints(np.array([0.0, 0.06]), 1e-3)
    with pytest.raises(ValueError, match="velocity_limit_m_s"):
        rig.play_setpoints(np.array([0.0, 0.002]), 1e-3)  # 2 m/s
    with pytest.raises(ValueError, match="at least 2"):
        rig.play_setpoints(np.array([0.0]), 1e-3)
    with pytest.raises(ValueError, match="point_period_s"):
        rig.play_setpoints(np.zeros(10), 50e-6)
    assert rig.setpoint_progress().state == "IDLE" and rig.setpoints.streamer is None


def test_a_host_trip_stops_the_streamer(rig, sim):
    period_s = 1e-3
    rig.play_setpoints(triangle(10.0, period_s, 0.004, 0.5), period_s)
    wait_until(lambda: rig.setpoint_progress().state == "PLAYING", 1.0, "PLAYING")
    streamer = rig.setpoints.streamer
    sim.faults.set("sensor_spike", channel="force", value=20_000.0, samples=1)  # host: SENSOR_SPIKE -> ESTOP
    fault(rig, "SENSOR_SPIKE", 2.0)
    wait_until(lambda: not streamer.alive, 1.0, "streamer stopped")
    sent = streamer.frames_sent
    time.sleep(0.1)
    assert streamer.frames_sent == sent and not streamer.finished  # nothing more after the trip
    assert "SETPOINT_STREAM_DEAD" not in [f.code for f in rig.faults]  # a stop, not a death
    wait_until(lambda: sim.truth()["mode"] != 3, 1.0, "STREAM left")


def test_check_setpoints_takes_the_period_in_whole_microseconds():
    from pzdrig.rig.setpoints import check_setpoints, stream_timeout_for

    limits = RigLimits()
    assert len(check_setpoints(limits, np.zeros(3), 100 * 1e-6)) == 3  # 9.999999999999999e-05 s is 100 µs
    assert len(check_setpoints(limits, np.zeros(3), 10e-3)) == 3
    for bad in (99e-6, 10.001e-3, 150.5e-6, float("nan")):
        with pytest.raises(ValueError, match="point_period_s"):
            check_setpoints(limits, np.zeros(3), bad)
    with pytest.raises(ValueError, match="not finite"):
        check_setpoints(limits, np.array([0.0, float("nan")]), 1e-3)
    assert (stream_timeout_for(1e-3), stream_timeout_for(10e-3), stream_timeout_for(100e-6)) == (0.25, 0.3, 0.25)


def test_stop_setpoints_holds_without_a_fault(rig, sim):
    period_s = 1e-3
    rig.play_setpoints(triangle(10.0, period_s, 0.004, 0.5), period_s)
    wait_until(lambda: rig.setpoint_progress().state == "PLAYING", 1.0, "PLAYING")
    time.sleep(0.3)
    rig.stop_setpoints()
    assert not rig.setpoints.streamer.alive
    wait_until(lambda: rig.setpoint_progress().state == "DONE", 0.5, "setpoint state DONE")
    time.sleep(0.4)  # longer than the 0.25 s stream timeout: stopped, not timed out
    assert rig.faults == [] and rig.status().state == "ENABLED_HOLD"
    assert sim.truth()["mode"] == 0 and abs(sim.truth()["velocity_m_s"]) < 1e-3
    assert 0 < rig.setpoint_progress().points_played < rig.setpoint_progress().points_total
