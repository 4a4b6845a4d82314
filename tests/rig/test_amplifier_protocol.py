"""Frame-exact tests of PiezoAmplifier over a real pty: the exact bytes written and the replies.

A scripted peer holds the pty master and answers each line; the driver opens the slave by path
through ``serial.serial_for_url`` like any real port.
"""

from __future__ import annotations

import pytest
from pzdrig.rig.drivers.amplifier import AmplifierStatus, PiezoAmplifier
from pzdrig.rig.link.serial_link import SerialLink, SerialLinkLost
from pzdrig.rig.protocol.amplifier_lines import AmplifierCommandError

# (call, [(bytes the driver must send, reply bytes)], expected return value)
PROTOCOL = [
    (lambda a: a.identify(), [(b"*IDN?\n", b"PZDRIG,PZA-150,SN0042,1.3\n")],
     {"manufacturer": "PZDRIG", "model": "PZA-150", "serial": "SN0042", "firmware": "1.3"}),
    (lambda a: a.set_voltage(75.5), [(b"VOLT 75.500\n", b"OK\n")], None),
    (lambda a: a.set_voltage(-20.0), [(b"VOLT -20.000\n", b"OK\n")], None),
    (lambda a: a.voltage_setpoint_v(), [(b"VOLT?\n", b"75.5\n")], 75.5),
    (lambda a: a.measured_voltage_v(), [(b"MEAS:VOLT?\n", b"74.93\n")], 74.93),
    (lambda a: a.measured_current_a(), [(b"MEAS:CURR?\n", b"0.0123\n")], 0.0123),
    (lambda a: a.output_on(), [(b"OUTP ON\n", b"OK\n")], None),
    (lambda a: a.output_off(), [(b"OUTP OFF\n", b"OK\n")], None),
    (lambda a: a.output_enabled(), [(b"OUTP?\n", b"1\n")], True),
    (lambda a: a.set_slew_rate(1000), [(b"SLEW 1000.000\n", b"OK\n")], None),
    (lambda a: a.slew_rate_v_per_s(), [(b"SLEW?\n", b"1000\n")], 1000.0),
    (lambda a: a.status(), [(b"STAT?\n", b"9\n")], AmplifierStatus(True, False, False, True, 9)),
    (lambda a: a.fault(), [(b"FAULT?\n", b'-300,"Overcurrent"\n')], (-300, "Overcurrent")),
    (lambda a: a.fault(), [(b"FAULT?\n", b'0,"No fault"\n')], (0, "No fault")),
    (lambda a: a.clear_faults(), [(b"FAULT:CLEAR\n", b"OK\n")], None),
    (lambda a: a.zero(), [(b"VOLT 0.000\n", b"OK\n"), (b"OUTP OFF\n", b"OK\n")], []),
    (lambda a: a.wait_voltage_settled(50.0, 0.5, 2.0),
     [(b"MEAS:VOLT?\n", b"10.0\n"), (b"MEAS:VOLT?\n", b"40.0\n"), (b"MEAS:VOLT?\n", b"49.8\n")], 49.8),
]


@pytest.mark.parametrize(("call", "script", "expected"), PROTOCOL, ids=[f"{i}" for i in range(len(PROTOCOL))])
def test_amplifier_protocol_is_exact(serial_peer_factory, call, script, expected):
    peer = serial_peer_factory(script)
    link = SerialLink(peer.port, timeout_s=1.0)
    link.open()
    try:
        assert call(PiezoAmplifier(link)) == expected
    finally:
        link.close()
    peer.join()
    assert peer.received == [sent for sent, _ in script]


@pytest.mark.parametrize(("voltage_v", "limit_text"), [
    (150.01, "voltage_max_v = 150.0 V"), (-20.5, "voltage_min_v = -20.0 V"), (float("nan"), "voltage_min_v"),
])
def test_voltage_outside_stack_range_is_refused_before_sending(serial_peer_factory, voltage_v, limit_text):
    peer = serial_peer_factory([(b"*IDN?\n", b"PZDRIG,PZA-150,1,1\n")])
    link = SerialLink(peer.port, timeout_s=1.0)
    link.open()
    amplifier = PiezoAmplifier(link)
    with pytest.raises(ValueError, match=limit_text):
        amplifier.set_voltage(voltage_v)
    amplifier.identify()  # the next line on the wire is the IDN, so nothing was sent before it
    link.close()
    peer.join()
    assert peer.received == [b"*IDN?\n"]


def test_narrower_configured_limit_is_named():
    amplifier = PiezoAmplifier(SerialLink("loop://"), voltage_min_v=0.0, voltage_max_v=100.0)
    with pytest.raises(ValueError, match="voltage_max_v = 100.0 V"):
        amplifier.set_voltage(120.0)
    with pytest.raises(ValueError, match="within -20.0…150.0 V"):
        amplifier.set_voltage_limits(-30.0, 100.0)


def test_error_reply_raises_with_code_and_message(serial_peer_factory):
    peer = serial_peer_factory([(b"SLEW 5.000\n", b'ERR -222,"Data out of range"\n')])
    link = SerialLink(peer.port, timeout_s=1.0)
    link.open()
    with pytest.raises(AmplifierCommandError) as error:
        PiezoAmplifier(link).set_slew_rate(5.0)
    link.close()
    assert (error.value.code, error.value.message) == (-222, "Data out of range")


def test_silent_amplifier_is_lost_after_timeout(serial_peer_factory):
    faults = []
    peer = serial_peer_factory([(b"MEAS:VOLT?\n", None)])  # reads the line, never answers
    link = SerialLink(peer.port, timeout_s=0.2, on_fault=lambda *f: faults.append(f))
    link.open()
    with pytest.raises(SerialLinkLost, match="no reply line"):
        PiezoAmplifier(link).measured_voltage_v()
    link.close()
    assert [f[0] for f in faults] == ["AMPLIFIER_LOST"]
    assert "timeout 0.200 s" in faults[0][1]


def test_hung_up_port_is_lost_and_reported_once(serial_peer_factory):
    faults = []
    peer = serial_peer_factory([(b"*IDN?\n", b"PZDRIG,PZA-150,1,1\n")])
    link = SerialLink(peer.port, timeout_s=0.5, on_fault=lambda *f: faults.append(f))
    link.open()
    amplifier = PiezoAmplifier(link)
    amplifier.identify()
    peer.join()
    peer.close()  # the far end hangs up
    for _ in range(2):
        with pytest.raises(SerialLinkLost):
            amplifier.measured_voltage_v()
    link.close()
    with pytest.raises(SerialLinkLost, match="not open"):
        amplifier.measured_voltage_v()
    assert [f[0] for f in faults] == ["AMPLIFIER_LOST"]


def test_loop_url_round_trip():
    """pyserial's loop:// echoes what is written: the driver sees its own line as the reply."""
    link = SerialLink("loop://", timeout_s=0.2)
    link.open()
    assert link.query("VOLT?") == "VOLT?"
    link.close()
