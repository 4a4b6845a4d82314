"""Unit tests of the Interlocks state machine (single class; the trip callback records calls)."""

from __future__ import annotations

import pytest
from pzdrig.rig.config import RigLimits
from pzdrig.rig.interlocks import Interlocks, Reaction


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def setup():
    trips: list[tuple] = []
    clock = Clock()
    limits = RigLimits(stroke_limit_m=0.03, force_limit_n=10_000.0, velocity_limit_m_s=0.5,
                       damper_temperature_limit_c=70.0, supply_pressure_min_pa=100e5,
                       stale_sample_periods=50, stale_sample_min_s=0.02, status_timeout_s=0.2)
    interlocks = Interlocks(limits, 5000.0, lambda fault, reaction, t: trips.append((fault, reaction, t)), clock)
    return interlocks, trips, clock


def feed(interlocks, counters, displacement_m=0.0, velocity_m_s=0.0, force_n=0.0):
    return [interlocks.check_sample(c, 1.0 + i, displacement_m, velocity_m_s, force_n) for i, c in enumerate(counters)]


def test_counter_wraps_without_fault(setup):
    interlocks, trips, _ = setup
    assert all(feed(interlocks, [65533, 65534, 65535, 0, 1, 2]))
    assert trips == []


def test_gap_across_wrap_counts_missing_frames(setup):
    interlocks, trips, _ = setup
    feed(interlocks, [65534, 65535, 2])  # 0 and 1 missing
    (fault, reaction, sample_time), = trips
    assert (fault.code, fault.value, reaction) == ("COUNTER_GAP", 2.0, Reaction.RAMP_TO_NEUTRAL)
    assert "from 65535 to 2" in fault.reason and "2 frame(s) missing (limit 0)" in fault.reason
    assert sample_time == 3.0 and interlocks.frames_missing == 2


def test_duplicate_is_discarded_and_recorded(setup):
    interlocks, trips, _ = setup
    assert feed(interlocks, [10, 11, 11, 12]) == [True, True, False, True]
    assert [t[0].code for t in trips] == ["COUNTER_DUPLICATE"]
    assert interlocks.frames_duplicated == 1


@pytest.mark.parametrize(("kwargs", "code", "text"), [
    ({"displacement_m": -0.0312}, "STROKE_LIMIT", "displacement -31.20 mm exceeds stroke_limit_m = ±30.00 mm"),
    ({"force_n": 10_001.0}, "FORCE_LIMIT", "force 10001 N exceeds force_limit_n = ±10000 N"),
    ({"velocity_m_s": 0.6}, "VELOCITY_LIMIT", "velocity 0.6000 m/s exceeds velocity_limit_m_s = ±0.5000 m/s"),
])
def test_sample_limits_trip_estop_with_value_and_limit(setup, kwargs, code, text):
    interlocks, trips, _ = setup
    feed(interlocks, [1, 2], **kwargs)
    (fault, reaction, sample_time), = trips  # latched: the second exceedance is only counted
    assert (fault.code, fault.source, reaction, sample_time) == (code, "host", Reaction.ESTOP, 1.0)
    assert fault.reason == text
    assert interlocks.repeats == 1


def test_values_at_the_limit_pass(setup):
    interlocks, trips, _ = setup
    feed(interlocks, [1], displacement_m=0.03, velocity_m_s=-0.5, force_n=-10_000.0)
    assert trips == []


def test_reset_clears_latch_and_trips_again(setup):
    interlocks, trips, _ = setup
    feed(interlocks, [1], force_n=20_000.0)
    interlocks.reset()
    assert interlocks.faults == [] and not interlocks.tripped
    feed(interlocks, [50], force_n=20_000.0)  # no gap fault after reset: counter tracking restarted
    assert [t[0].code for t in trips] == ["FORCE_LIMIT", "FORCE_LIMIT"]
    assert len(interlocks.fault_history) == 2


def test_status_temperature_and_pressure(setup):
    interlocks, trips, _ = setup
    interlocks.check_status("ENABLED_HOLD", 0, 50e5, 25.0, 1.0)  # low pressure while not running: fine
    assert trips == []
    interlocks.check_status("RUNNING", 0, 50e5, 70.5, 1.1)
    codes = {t[0].code: t for t in trips}
    assert "70.50 °C exceeds damper_temperature_limit_c = 70.00 °C" in codes["TEMPERATURE_LIMIT"][0].reason
    assert codes["TEMPERATURE_LIMIT"][1] is Reaction.ESTOP
    assert "50.0 bar is below supply_pressure_min_pa = 100.0 bar" in codes["SUPPLY_PRESSURE_LOW"][0].reason


def test_rig_fault_bits_in_status_are_recorded_once(setup):
    interlocks, trips, _ = setup
    interlocks.check_status("FAULT", 1 << 6, 0.0, 25.0, 1.0)
    interlocks.check_status("FAULT", 1 << 6, 0.0, 25.0, 1.05)
    (fault, reaction, _), = trips
    assert (fault.code, fault.source, reaction) == ("SUPPLY_PRESSURE_LOST", "rig", Reaction.HOLD)


def test_rig_fault_frame_after_status_bit_is_not_double_counted(setup):
    interlocks, trips, _ = setup
    interlocks.on_rig_fault("HEARTBEAT_LOST", "RAMP_TO_NEUTRAL", 1 << 1, 0.0)
    interlocks.check_status("FAULT", 1 << 1, 210e5, 25.0, 1.0)
    (fault, reaction, _), = trips
    assert (fault.code, fault.source, reaction) == ("HEARTBEAT_LOST", "rig", Reaction.NONE)
    assert "rig action RAMP_TO_NEUTRAL" in fault.reason


def test_stale_samples(setup):
    interlocks, trips, clock = setup
    interlocks.expect_samples(5000.0)
    assert interlocks.stale_sample_s == pytest.approx(0.02)  # max(50 / 5000 Hz, 0.02 s)
    interlocks.check_sample(1, clock.now, 0, 0, 0)
    clock.now += 0.019
    interlocks.check_timeouts()
    assert trips == []
    clock.now += 0.002
    interlocks.check_timeouts()
    (fault, reaction, _), = trips
    assert fault.code == "STALE_FEEDBACK" and reaction is Reaction.ESTOP
    assert "no SAMPLE for 0.021 s (limit 0.020 s" in fault.reason


def test_no_first_sample_is_stale_after_grace(setup):
    interlocks, trips, clock = setup
    interlocks.expect_samples(100.0)  # limit max(0.5 s, 0.02 s), + 0.5 s grace for the first frame
    clock.now += 0.9
    interlocks.check_timeouts()
    assert trips == []
    clock.now += 0.2
    interlocks.check_timeouts()
    assert [t[0].code for t in trips] == ["STALE_FEEDBACK"]


def test_stale_status(setup):
    interlocks, trips, clock = setup
    interlocks.expect_status(True)
    clock.now += 0.1
    interlocks.check_status("ENABLED_HOLD", 0, 210e5, 25.0, clock.now)
    clock.now += 0.19
    interlocks.check_timeouts()
    assert trips == []
    clock.now += 0.02
    interlocks.check_timeouts()
    (fault, _, _), = trips
    assert fault.reason == "no RIG_STATUS for 0.210 s (limit status_timeout_s = 0.200 s)"


def test_disarmed_checks_never_trip(setup):
    interlocks, trips, clock = setup
    clock.now += 100
    interlocks.check_timeouts()
    assert trips == []


def test_force_spike_within_force_limit_trips_sensor_spike(setup):
    interlocks, trips, _ = setup
    interlocks.check_sample(1, 1.0, 0.0, 0.0, 1000.0)
    interlocks.check_sample(2, 1.1, 0.0, 0.0, 7000.0)  # +6 kN in one sample, below the 10 kN limit
    (fault, reaction, _), = trips
    assert (fault.code, reaction) == ("SENSOR_SPIKE", Reaction.ESTOP)
    assert fault.reason == "force jumped by 6000.00 N in one sample (limit force_jump_limit = 5000.00 N)"


def test_frozen_channel_trips_but_noisy_channels_do_not(setup):
    interlocks, trips, _ = setup
    limit = interlocks.limits.frozen_sensor_samples
    for n in range(limit + 5):
        noise = (n * 7919) % 13 * 1e-5  # displacement and velocity keep changing, force stuck
        interlocks.check_sample(n, float(n), noise, noise * 10, 1234.0)
    (fault, reaction, _), = trips
    assert fault.code == "SENSOR_FROZEN" and reaction is Reaction.ESTOP
    assert f"force stuck at 1234.00 N for {limit} consecutive samples" in fault.reason
