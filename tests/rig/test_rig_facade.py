"""The Rig facade on a real virtual bus and a real pty, against the test's own view of the wire.

The test peer plays the rig controller's wire (RIG_STATUS beacon, SAMPLE frames it chooses) and a
pty responder plays the amplifier's; the assertions are on the exact frames and lines the Rig sends
when it connects and when interlocks trip.
"""

from __future__ import annotations

import threading

import can
import pytest
from pzdrig.rig.config import CanConfig, RigConfig, RigLimits
from pzdrig.rig.rig import Rig, RigError, RigFaulted
from rig_helpers import AmplifierResponder, StatusBeacon, recv_id, wait_until


def sample_frame(counter: int, displacement_mm: float = 0.0, velocity_mm_s: float = 0.0, force_n: int = 0) -> can.Message:
    data = (counter.to_bytes(2, "little") + round(displacement_mm * 100).to_bytes(2, "little", signed=True)
            + round(velocity_mm_s * 10).to_bytes(2, "little", signed=True) + force_n.to_bytes(2, "little", signed=True))
    return can.Message(arbitration_id=0x180, data=data, is_extended_id=False)



@pytest.fixture
def amplifier():
    responder = AmplifierResponder()
    yield responder
    responder.close()


@pytest.fixture
def beacon(peer):
    b = StatusBeacon(peer)
    yield b
    b.close()


@pytest.fixture
def rig(channel, peer, beacon, amplifier):
    config = RigConfig(can=CanConfig(interface="virtual", channel=channel), amplifier_url=amplifier.port,
                       sample_rate_hz=100, limits=RigLimits(force_limit_n=10_000, stale_sample_min_s=0.5, status_timeout_s=0.5,
                                                            frozen_sensor_samples=0))
    r = Rig.from_config(config)
    r.connect()
    yield r
    r.close()


def test_connect_sends_limits_sampling_and_zeroes_amplifier(channel, peer, beacon, amplifier):
    config = RigConfig(can=CanConfig(interface="virtual", channel=channel), amplifier_url=amplifier.port,
                       sample_rate_hz=5000)
    with Rig.from_config(config) as rig:
        # 50.00 mm, 20000 N, 1000.0 mm/s, 80.0 degC; then 5000 Hz + stream (bit 16) + monitor (bit 17)
        assert bytes(recv_id(peer, 0x120).data).hex() == "8813204e10272003"
        assert bytes(recv_id(peer, 0x111).data).hex() == "88130300"
        assert recv_id(peer, 0x100).data[1] == 0  # heartbeat, host idle
        assert amplifier.lines[:3] == ["*IDN?", "VOLT 0.000", "OUTP OFF"]
        snapshot = rig.config_snapshot()
        assert snapshot["amplifier_identity"]["serial"] == "TEST" and len(snapshot["dbc_sha256"]) == 64
        assert rig.status().state == "ENABLED_HOLD" and rig.status().damper_temperature_c == pytest.approx(23.45)
    assert recv_id(peer, 0x110).data[0] & 0x0F == 3  # close(): ramp to neutral


def test_connect_without_rig_status_fails_naming_the_bus(channel, amplifier):
    config = RigConfig(can=CanConfig(interface="virtual", channel=channel), amplifier_url=amplifier.port)
    with pytest.raises(RigError, match=f"no RIG_STATUS.*{channel}"):
        Rig.from_config(config).connect(status_timeout_s=0.2)


def test_force_limit_trip_sends_estop_and_zeroes_amplifier(rig, peer, amplifier, beacon):
    faults = []
    rig.add_fault_listener(faults.append)
    rig.set_voltage(80.0)
    assert amplifier.lines[-2:] == ["VOLT 80.000", "OUTP ON"]
    peer.send(sample_frame(1, 1.0, 10.0, 9_000))
    peer.send(sample_frame(2, 1.0, 10.0, 12_000))  # above force_limit_n = 10000 N
    estop = recv_id(peer, 0x080)
    assert bytes(estop.data) == b"\xa5\x01"  # magic, source = interlock
    wait_until(lambda: amplifier.lines[-2:] == ["VOLT 0.000", "OUTP OFF"])
    (fault,) = rig.faults
    assert fault.code == "FORCE_LIMIT" and fault.source == "host" and fault.value == 12_000
    assert "12000 N exceeds force_limit_n = ±10000 N" in fault.reason
    assert faults == [fault]
    assert len(rig.trip_latencies_s) == 1 and 0 < rig.trip_latencies_s[0] < 1.0
    wait_until(lambda: recv_id(peer, 0x100).data[1] == 2)  # heartbeat says host FAULT
    with pytest.raises(RigFaulted, match="FORCE_LIMIT"):
        rig.start_sine(0.01, 1.0)
    with pytest.raises(RigError, match="did not report DISABLED"):
        rig.reset_faults(confirm_timeout_s=0.2)  # the beacon still says ENABLED_HOLD
    beacon.data = bytes.fromhex("0000000034082909")  # now the rig confirms DISABLED
    rig.reset_faults()
    assert bytes(recv_id(peer, 0x101).data) == b"\x00\x00"  # hydraulics off clears the rig's latch
    assert "FAULT:CLEAR" in amplifier.lines
    assert rig.faults == []


def test_sine_beyond_limits_is_refused_naming_the_limit(rig, peer):
    with pytest.raises(ValueError, match="stroke_limit_m = 50.00 mm"):
        rig.start_sine(0.04, 1.0, offset_m=0.02)
    with pytest.raises(ValueError, match="velocity_limit_m_s = 1.0000 m/s"):
        rig.start_sine(0.03, 10.0)
    with pytest.raises(ValueError, match="voltage_max_v = 150.0 V"):
        rig.set_voltage(151.0)


def test_stale_rig_status_trips_estop(rig, peer, beacon, amplifier):
    beacon.running.clear()  # the rig controller goes silent
    assert bytes(recv_id(peer, 0x080, timeout_s=2.0).data) == b"\xa5\x01"
    wait_until(lambda: any(f.code == "STALE_FEEDBACK" for f in rig.faults))
    assert "no RIG_STATUS" in rig.faults[0].reason
    wait_until(lambda: amplifier.lines[-2:] == ["VOLT 0.000", "OUTP OFF"])


def test_counter_gap_ramps_to_neutral(rig, peer):
    for counter in (10, 11, 14):
        peer.send(sample_frame(counter))
    assert recv_id(peer, 0x110).data[0] & 0x0F == 3
    wait_until(lambda: rig.faults)
    assert rig.faults[0].code == "COUNTER_GAP" and "2 frame(s) missing" in rig.faults[0].reason


def test_sample_listener_gets_si_and_its_exception_is_a_fault(rig, peer):
    samples = []

    def listener(sample):
        samples.append(sample)
        if len(samples) == 2:
            raise RuntimeError("recorder broke")

    rig.add_sample_listener(listener)
    peer.send(sample_frame(100, 12.34, -56.7, 890))
    peer.send(sample_frame(101, 12.34, -56.7, 890))
    wait_until(lambda: rig.faults)
    assert samples[0].counter == 100
    assert samples[0].displacement_m == pytest.approx(0.01234)
    assert samples[0].velocity_m_s == pytest.approx(-0.0567)
    assert samples[0].force_n == 890
    assert rig.faults[0].code == "LISTENER_ERROR" and "recorder broke" in rig.faults[0].reason


def test_raising_frame_listener_is_a_fault_with_safe_state(rig, peer, amplifier):
    class Exploding(can.Listener):
        def on_message_received(self, msg: can.Message) -> None:
            raise OSError("log disk full")

    rig.add_frame_listener(Exploding())
    peer.send(sample_frame(1))
    assert recv_id(peer, 0x110).data[0] & 0x0F == 3  # ramp to neutral
    wait_until(lambda: any(f.code == "LISTENER_ERROR" for f in rig.faults))
    assert "log disk full" in next(f.reason for f in rig.faults if f.code == "LISTENER_ERROR")
    wait_until(lambda: amplifier.lines[-2:] == ["VOLT 0.000", "OUTP OFF"])
    assert not any(f.code == "READER_DEAD" for f in rig.faults)  # the reader goes on


def test_amplifier_disconnect_is_lost_and_actuator_stopped(rig, peer, amplifier):
    amplifier.silent = True
    wait_until(lambda: any(f.code == "AMPLIFIER_LOST" for f in rig.faults), timeout_s=3.0)
    assert recv_id(peer, 0x110).data[0] & 0x0F == 3  # ramp to neutral


def test_estop_and_safe_state_never_raise_with_both_devices_gone(rig, peer, amplifier):
    amplifier.close()
    rig.estop("operator pressed the button")
    assert bytes(recv_id(peer, 0x080).data) == b"\xa5\x00"  # source = host API
    assert any(f.code == "ESTOP" and "operator pressed the button" in f.reason for f in rig.faults)
    rig._link._bus.shutdown()  # the CAN interface vanishes too
    rig.safe_state("test")
    rig.estop("again")
    rig.close()
    rig.close()


def test_connect_to_a_rig_latched_in_fault_records_rig_faults_without_deadlock(channel, peer, amplifier):
    """The rig is already in FAULT (bits: HEARTBEAT_LOST | ESTOP) when we connect: the status frame
    trips before the amplifier port is open; connect must still finish and zero the amplifier."""
    beacon = StatusBeacon(peer, data=bytes.fromhex("0400820034082909"))  # state 4 FAULT, bits 0x0082
    config = RigConfig(can=CanConfig(interface="virtual", channel=channel), amplifier_url=amplifier.port,
                       sample_rate_hz=100)
    rig = Rig.from_config(config)
    done = threading.Event()
    errors = []

    def connect():
        try:
            rig.connect()
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)
        done.set()

    threading.Thread(target=connect, daemon=True).start()
    try:
        assert done.wait(5.0), "connect() hung"
        assert errors == []
        assert sorted(f.code for f in rig.faults) == ["ESTOP", "HEARTBEAT_LOST"]
        assert all(f.source == "rig" for f in rig.faults)
        assert amplifier.lines[:3] == ["*IDN?", "VOLT 0.000", "OUTP OFF"]
        assert "AMPLIFIER_LOST" not in [f.code for f in rig.faults]
    finally:
        rig.close()
        beacon.close()


def test_cached_voltage_follows_the_amplifier_poll_without_asking(rig, amplifier, peer):
    """``last_measured_voltage_v`` is the amplifier worker's poll: it changes when the amplifier's
    answer changes although nobody calls ``measured_voltage_v()``; its age is that of the poll."""
    wait_until(lambda: rig.last_measured_voltage_v == 0.0)
    queries_before = amplifier.lines.count("MEAS:VOLT?")
    amplifier.replies["MEAS:VOLT?"] = "42.5"
    wait_until(lambda: rig.last_measured_voltage_v == pytest.approx(42.5))
    assert 0.0 <= rig.last_measured_voltage_age_s < 10.0
    assert amplifier.lines.count("MEAS:VOLT?") > queries_before  # the worker asked, not the test
    before_reads = amplifier.lines.count("MEAS:VOLT?")
    for _ in range(500):  # reading the cache is no serial traffic (at most one concurrent worker poll)
        assert rig.last_measured_voltage_v == pytest.approx(42.5)
    assert amplifier.lines.count("MEAS:VOLT?") - before_reads <= 1
    health = rig.link_health()
    assert health["reader_alive"] and health["heartbeat_alive"] and health["frames_received"] > 0
    assert health["heartbeat_max_interval_s"] == rig.heartbeat_max_interval_s > 0.0
    assert health["listener_frames_dropped"] == 0


def test_cached_voltage_is_nan_with_infinite_age_before_any_measurement(channel, amplifier):
    rig = Rig.from_config(RigConfig(can=CanConfig(interface="virtual", channel=channel),
                                    amplifier_url=amplifier.port))
    assert rig.last_measured_voltage_v != rig.last_measured_voltage_v  # NaN
    assert rig.last_measured_voltage_age_s == float("inf")
    assert not rig.link_health()["reader_alive"]
