"""The simulated amplifier's line protocol over the in-process pyserial URL pzdsim://."""

from __future__ import annotations

import time

import numpy as np
import pytest
import serial
from pzdrig.rig.sim import SimulatedRig
from pzdrig.rig.sim.amplifier_model import AmplifierParams
from pzdrig.rig.sim.plant import PlantParams


def query(port: serial.SerialBase, line: str) -> str:
    port.write((line + "\n").encode("ascii"))
    return port.readline().decode("ascii").rstrip("\n")


def test_line_protocol_replies_one_line_per_command(sim):
    port = serial.serial_for_url(sim.amplifier_url, timeout=0.5)
    assert query(port, "*IDN?").startswith("PZDRIG,PZA-150,")
    assert query(port, "VOLT 200") == 'ERR -222,"Data out of range"'
    assert query(port, "VOLT -20.5") == 'ERR -222,"Data out of range"'
    assert query(port, "FOO") == 'ERR -100,"Command error"'
    assert query(port, "SLEW 0.5") == 'ERR -222,"Data out of range"'
    assert query(port, "SLEW 1000") == "OK" and float(query(port, "SLEW?")) == 1000.0
    assert query(port, "VOLT 50") == "OK" and float(query(port, "VOLT?")) == 50.0
    assert query(port, "OUTP?") == "0" and abs(float(query(port, "MEAS:VOLT?"))) < 0.05
    assert query(port, "OUTP ON") == "OK"
    assert int(query(port, "STAT?")) & 0b011 == 0b011  # on, slewing at 1000 V/s
    time.sleep(0.1)
    assert float(query(port, "MEAS:VOLT?")) == pytest.approx(50.0, abs=0.1)
    assert query(port, "FAULT?") == '0,"No fault"' and query(port, "FAULT:CLEAR") == "OK"
    port.close()


def test_current_limit_against_stack_capacitance():
    # 10 mA into the 7 uF stack: at most 1429 V/s whatever SLEW says
    params = PlantParams(amplifier=AmplifierParams(current_limit_a=0.010))
    with SimulatedRig(params=params, seed=3) as sim:
        port = serial.serial_for_url(sim.amplifier_url, timeout=0.5)
        assert query(port, "SLEW 100000") == "OK"
        assert query(port, "OUTP ON") == "OK"
        assert query(port, "VOLT 150") == "OK"
        time.sleep(0.03)
        assert int(query(port, "STAT?")) & 0b111 == 0b111  # on, slewing, current limit
        assert float(query(port, "MEAS:CURR?")) == pytest.approx(0.010, rel=0.05)
        # the ramp rate on the plant's own clock (not wall time): i/C
        points = []
        while (truth := sim.truth())["amplifier_voltage_v"] < 149.9:
            points.append((truth["time_s"], truth["amplifier_voltage_v"]))
            time.sleep(0.005)
        t, v = np.array([p for p in points if 5.0 < p[1] < 145.0]).T
        assert np.polyfit(t, v, 1)[0] == pytest.approx(0.010 / 7.0e-6, rel=0.02)
        deadline = time.monotonic() + 0.5
        while int(query(port, "STAT?")) != 1:  # on, no longer slewing (MEAS:VOLT? has 5 mV noise)
            assert time.monotonic() < deadline, "still slewing 0.5 s after reaching 150 V"
            time.sleep(0.005)
        port.close()


def test_output_drops_to_zero_when_the_line_closes(sim):
    port = serial.serial_for_url(sim.amplifier_url, timeout=0.5)
    query(port, "VOLT 120")
    query(port, "OUTP ON")
    time.sleep(0.05)
    assert sim.truth()["amplifier_voltage_v"] == pytest.approx(120.0, abs=0.1)
    port.close()
    time.sleep(0.05)
    assert abs(sim.truth()["amplifier_voltage_v"]) < 0.01
    port = serial.serial_for_url(sim.amplifier_url, timeout=0.5)
    assert query(port, "OUTP?") == "0" and float(query(port, "VOLT?")) == 0.0
    port.close()


def test_unknown_instance_is_a_clear_error():
    import pzdrig.rig.sim  # noqa: F401  (registers pzdsim://)

    with pytest.raises(serial.SerialException, match="no simulated amplifier named 'nobody'"):
        serial.serial_for_url("pzdsim://nobody")
