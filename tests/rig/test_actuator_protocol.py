"""Frame-exact protocol tests of HydraulicActuator on a real python-can virtual bus.

PyMeasure ``expected_protocol`` style: each driver method with the exact frame (id + data bytes)
it puts on the wire; and each feedback frame the rig answers with, with the SI values it yields.
Expected bytes were worked out by hand from the DBC bit layout (see the comments).
"""

from __future__ import annotations

import threading

import can
import pytest
from pzdrig.rig.drivers.actuator import HydraulicActuator, StatusFrame
from pzdrig.rig.link.can_link import CanLink
from rig_helpers import recv_id

# (method, args, expected id, expected data hex)
COMMANDS = [
    ("enable_hydraulics", (), 0x101, "015a"),  # enable bit 0 = 1, key 0x5A in byte 1
    ("disable_hydraulics", (), 0x101, "0000"),
    ("configure_sampling", (5000,), 0x111, "88130100"),  # 5000 = 0x1388, stream bit 16
    ("configure_sampling", (100, False), 0x111, "64000000"),
    ("configure_sampling", (5000, True, True), 0x111, "88130300"),  # + monitor_enable bit 17
    # SETPOINT_CONFIG: 1000 us = 0x03E8, 250 ms = 0x00FA, reset bit 32
    ("configure_setpoints", (0.001, 0.25), 0x112, "e803fa0001"),
    ("configure_setpoints", (100e-6, 1.0, False), 0x112, "6400e80300"),
    # SETPOINT_STREAM: counter 5; byte 1 = end (bit 8) | 3 points << 9 = 0x07; 1.00 mm = 100, -2.50 mm = -250
    # (0xFF06), 327.67 mm = 32767 (0x7FFF)
    ("send_setpoints", (5, [0.001, -0.0025, 0.32767], True), 0x113, "0507640006ffff7f"),
    ("send_setpoints", (255, [0.0]), 0x113, "ff02000000000000"),  # 1 point << 9, no end; unused points 0
    ("start_stream", (), 0x110, "0400000000000000"),  # waveform_mode 4 STREAM
    # 50.00 mm -> 5000, 20000 N, 1000.0 mm/s -> 10000, 80.0 degC -> 800
    ("configure_limits", (0.05, 20000.0, 1.0, 80.0), 0x120, "8813204e10272003"),
    # mode 1 | 22.00 mm -> 2200 << 4 | 1.000 Hz -> 1000 << 20 | offset 0 << 36 | 10 cycles << 52
    ("start_sine", (0.022, 1.0, 0.0, 10), 0x110, "8189803e0000a000"),
    # 12.34 mm, 2.5 Hz, offset -5.50 mm (two's complement 16 bit), continuous
    ("start_sine", (0.01234, 2.5, -0.0055, 0), 0x110, "214d409ca0dd0f00"),
    ("hold", (), 0x110, "0200000000000000"),
    ("ramp_to_neutral", (), 0x110, "0300000000000000"),
    ("stop", (), 0x110, "0000000000000000"),
    ("estop", (), 0x080, "a500"),  # magic 0xA5, source 0 = host
    ("estop", (1,), 0x080, "a501"),  # source 1 = interlock
]


@pytest.fixture
def actuator(channel: str):
    link = CanLink({"interface": "virtual", "channel": channel})
    link.open()
    yield HydraulicActuator(link)
    link.close()


@pytest.mark.parametrize(("method", "args", "frame_id", "data_hex"), COMMANDS,
                         ids=[f"{c[0]}{c[1]}" for c in COMMANDS])
def test_command_frames_are_exact(actuator, peer, method, args, frame_id, data_hex):
    getattr(actuator, method)(*args)
    message = recv_id(peer, frame_id)
    assert (message.arbitration_id, bytes(message.data).hex(), message.is_extended_id) == (frame_id, data_hex, False)


@pytest.mark.parametrize(("call", "field", "limit"), [
    (lambda a: a.start_sine(0.7, 1.0), "amplitude_m", "0.65535"),
    (lambda a: a.start_sine(0.01, 70.0), "frequency_hz", "65.535"),
    (lambda a: a.start_sine(0.01, 1.0, 0.4), "offset_m", "0.32767"),
    (lambda a: a.start_sine(0.01, 1.0, 0.0, 5000), "cycles", "4095"),
    (lambda a: a.configure_sampling(6000), "sample_rate_hz", "5000"),
    (lambda a: a.configure_sampling(0), "sample_rate_hz", "5000"),
    (lambda a: a.start_sine(float("nan"), 1.0), "amplitude_m", "0.65535"),
    (lambda a: a.configure_setpoints(50e-6, 0.1), "point_period_s", "0.0001"),
    (lambda a: a.configure_setpoints(0.011, 0.1), "point_period_s", "0.01"),
    (lambda a: a.configure_setpoints(0.001, 2.0), "stream_timeout_s", "1.0"),
    (lambda a: a.configure_setpoints(150.5e-6, 0.1), "point_period_s", "whole µs"),
    (lambda a: a.send_setpoints(0, [0.0] * 4), "points in a SETPOINT_STREAM frame", "1…3"),
    (lambda a: a.send_setpoints(0, []), "points in a SETPOINT_STREAM frame", "1…3"),
    (lambda a: a.send_setpoints(0, [0.4]), "point_0_m", "0.32767"),
    (lambda a: a.send_setpoints(256, [0.0]), "setpoint_counter", "255"),
])
def test_out_of_range_commands_name_field_and_limit_and_send_nothing(actuator, peer, call, field, limit):
    with pytest.raises(ValueError) as error:
        call(actuator)
    assert field in str(error.value) and limit in str(error.value)
    assert peer.recv(timeout=0.05) is None


# (frame id, data hex) the rig answers with -> SI values the driver yields
SAMPLES = [
    # counter 1, 12.34 mm = 1234, -100.5 mm/s = -1005, 2500 N
    ("01 00 d2 04 13 fc c4 09", (1, 0.01234, -0.1005, 2500.0)),
    # counter 65535, -327.68 mm, 3276.7 mm/s, -32768 N (range ends)
    ("ff ff 00 80 ff 7f 00 80", (65535, -0.32768, 3.2767, -32768.0)),
]


@pytest.mark.parametrize(("data_hex", "expected"), SAMPLES)
def test_sample_frames_decode_to_si(actuator, peer, data_hex, expected):
    received: list[tuple] = []
    done = threading.Event()

    def on_sample(counter, host_time_s, displacement_m, velocity_m_s, force_n, *monitor):
        received.append((counter, displacement_m, velocity_m_s, force_n, host_time_s))
        done.set()

    actuator.on_sample = on_sample
    peer.send(can.Message(arbitration_id=0x180, data=bytes.fromhex(data_hex), is_extended_id=False))
    assert done.wait(1.0)
    counter, displacement_m, velocity_m_s, force_n, host_time_s = received[0]
    assert counter == expected[0]
    assert displacement_m == pytest.approx(expected[1], abs=1e-12)
    assert velocity_m_s == pytest.approx(expected[2], abs=1e-12)
    assert force_n == expected[3]
    assert host_time_s > 0


def test_status_frame_decodes_to_si(actuator, peer):
    got: list[StatusFrame] = []
    done = threading.Event()
    actuator.on_status = lambda status: (got.append(status), done.set())
    # state 2 RUNNING | cycles 17 << 4, fault bits 0x0008, 210.0 bar = 2100, 23.45 degC = 2345
    peer.send(can.Message(arbitration_id=0x200, data=bytes.fromhex("1201080034082909"), is_extended_id=False))
    assert done.wait(1.0)
    status = got[0]
    assert (status.state, status.cycles_done, status.fault_bits) == ("RUNNING", 17, 8)
    assert status.supply_pressure_pa == pytest.approx(210e5)
    assert status.damper_temperature_c == pytest.approx(23.45)
    assert actuator.latest_status is status


def test_fault_frame_decodes(actuator, peer):
    got = []
    done = threading.Event()
    actuator.on_rig_fault = lambda frame: (got.append(frame), done.set())
    # code 3 FORCE_LIMIT, action 2 RAMP_TO_NEUTRAL, bits 1 << 3, value 20500.000 N = 20500000
    peer.send(can.Message(arbitration_id=0x090, data=bytes.fromhex("0302080020ce3801"), is_extended_id=False))
    assert done.wait(1.0)
    frame = got[0]
    assert (frame.name, frame.action, frame.fault_bits) == ("FORCE_LIMIT", "RAMP_TO_NEUTRAL", 8)
    assert frame.value == pytest.approx(20500.0)


def test_short_sample_frame_is_reported_invalid(actuator, peer):
    reasons: list[str] = []
    done = threading.Event()
    actuator.on_invalid_frame = lambda reason: (reasons.append(reason), done.set())
    peer.send(can.Message(arbitration_id=0x180, data=b"\x01\x00\x02", is_extended_id=False))
    assert done.wait(1.0)
    assert "3 data bytes" in reasons[0] and "expected 8" in reasons[0]


def test_sample_monitor_is_joined_to_the_sample_of_its_counter(actuator, peer):
    """SAMPLE_MONITOR (0x181) then SAMPLE (0x180) with the same counter: one handler call with all values;
    a SAMPLE without its monitor (monitor on) gets NaN and an on_monitor_gap call with the counter."""
    import math

    received: list[tuple] = []
    gaps: list[tuple[int, int]] = []
    done = threading.Event()
    actuator.on_sample = lambda *values: (received.append(values), done.set() if len(received) == 3 else None)
    actuator.on_monitor_gap = lambda counter, in_a_row: gaps.append((counter, in_a_row))
    actuator.configure_sampling(1000, True, True)
    # counter 7; 60.25 V = 6025 (0x1789); -0.1234 A = -1234 (0xFB2E); setpoint -3.00 mm = -300 (0xFED4)
    peer.send(can.Message(arbitration_id=0x181, data=bytes.fromhex("070089172efbd4fe"), is_extended_id=False))
    peer.send(can.Message(arbitration_id=0x180, data=bytes.fromhex("0700d20400000000"), is_extended_id=False))
    peer.send(can.Message(arbitration_id=0x180, data=bytes.fromhex("0800d20400000000"), is_extended_id=False))
    peer.send(can.Message(arbitration_id=0x180, data=bytes.fromhex("0900d20400000000"), is_extended_id=False))
    assert done.wait(1.0)
    counter, _, displacement_m, _, _, voltage_v, current_a, setpoint_m = received[0]
    assert (counter, displacement_m) == (7, pytest.approx(0.01234))
    assert voltage_v == pytest.approx(60.25) and current_a == pytest.approx(-0.1234) and setpoint_m == pytest.approx(-0.003)
    assert [values[0] for values in received[1:]] == [8, 9]  # the monitor of 7 is not reused
    assert all(math.isnan(v) for values in received[1:] for v in values[5:])
    assert gaps == [(8, 1), (9, 2)] and actuator.monitor_gaps == 2


def test_setpoint_status_frame_decodes(actuator, peer):
    got = []
    done = threading.Event()
    actuator.on_setpoint_status = lambda status: (got.append(status), done.set())
    # state 2 PLAYING, last counter 0x2A, free 4000 = 0x0FA0, played 70000 = 0x00011170
    peer.send(can.Message(arbitration_id=0x201, data=bytes.fromhex("022aa00f70110100"), is_extended_id=False))
    assert done.wait(1.0)
    status = got[0]
    assert (status.state, status.last_counter, status.buffer_free, status.points_played) == ("PLAYING", 42, 4000, 70000)
    assert actuator.latest_setpoint_status is status
