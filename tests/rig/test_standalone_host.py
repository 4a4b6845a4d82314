"""The Rig facade against ``pzdrig sim-rig`` as its own process: python-can socketcand over 127.0.0.1
and the amplifier on the pty it prints, exactly as with networked hardware. Faults are switched
through the sim's JSON-lines control channel."""

from __future__ import annotations

import json
import socket
import sys
import time

import numpy as np
import pytest
from pzdrig.rig.rig import Rig
from pzdrig.rig.sim.launcher import SimRigProcess
from rig_helpers import standalone_rig_config, wait_until

pytest.importorskip("pzdrig.rig.sim.standalone", reason="rig.sim standalone not available")


class Control:
    def __init__(self, host: str, port: int) -> None:
        self.sock = socket.create_connection((host, port), timeout=5)
        self.file = self.sock.makefile("rw")

    def __call__(self, **request) -> dict:
        self.file.write(json.dumps(request) + "\n")
        self.file.flush()
        reply = json.loads(self.file.readline())
        assert reply["ok"], reply
        return reply

    def close(self) -> None:
        self.sock.close()


def start_sim_rig() -> SimRigProcess:
    """Start ``pzdrig sim-rig``, failing (not hanging) when it prints no startup line in time.

    One startup in a full-suite run (load average ~0) hung with the line never reaching the pipe;
    the cause is not found yet, so a start that prints nothing in time is retried once, and reported.
    """
    for attempt in (1, 2):
        try:
            return SimRigProcess(seed=5)
        except TimeoutError as exc:
            print(f"sim-rig start attempt {attempt}: {exc}", file=sys.stderr)
        except RuntimeError as exc:
            pytest.fail(str(exc))
    pytest.fail("sim-rig printed no startup line, twice")


@pytest.fixture
def standalone():
    sim = start_sim_rig()
    try:
        info = sim.endpoints
        control = Control(info["control"]["host"], info["control"]["port"])
        yield info, control
        control.close()
    finally:
        sim.stop()



def test_rig_over_socketcand_and_pty(standalone):
    info, control = standalone
    config = standalone_rig_config(info, 2000)
    rig = Rig.from_config(config)
    rig.connect()
    try:
        samples = []
        rig.add_sample_listener(samples.append)
        rig.enable_hydraulics()
        wait_until(lambda: rig.status().state == "ENABLED_HOLD")
        rig.set_voltage(45.0)
        assert rig.wait_voltage_settled(0.5, 2.0) == pytest.approx(45.0, abs=0.5)
        rig.start_sine(0.006, 2.0)
        wait_until(lambda: rig.status().state == "RUNNING")
        time.sleep(1.0)
        x = np.array([s.displacement_m for s in samples[-1000:]])
        assert (x.max() - x.min()) / 2 == pytest.approx(0.006, rel=0.15)
        assert rig.faults == [] and rig.interlocks.frames_missing == 0
        assert rig.config_snapshot()["can_channel_info"].startswith("socketcand on can0@127.0.0.1")

        control(cmd="set", fault="amplifier_disconnect")
        wait_until(lambda: any(f.code == "AMPLIFIER_LOST" for f in rig.faults), 3.0, "AMPLIFIER_LOST")
        wait_until(lambda: control(cmd="truth")["truth"]["mode"] != 1, 2.0, "sine stopped")
        truth = control(cmd="truth")["truth"]
        assert abs(truth["amplifier_voltage_v"]) < 0.5
        wait_until(lambda: abs(control(cmd="truth")["truth"]["velocity_m_s"]) < 2e-3, 3.0, "actuator still")
    finally:
        rig.close()


def test_streamed_reference_and_monitor_over_socketcand(standalone):
    """play_setpoints through socketcand to ``pzdrig sim-rig``: every point sent is played, the monitor
    carries the stack voltage and the reference on the sample clock."""
    info, control = standalone
    rig = Rig.from_config(standalone_rig_config(info, 1000))
    rig.connect()
    try:
        samples = []
        rig.add_sample_listener(samples.append)
        rig.enable_hydraulics()
        wait_until(lambda: rig.status().state == "ENABLED_HOLD")
        rig.set_voltage(30.0)
        rig.wait_voltage_settled(0.5, 2.0)
        period_s = 1e-3
        t = np.arange(2000) * period_s
        points = 0.003 * np.sin(2 * np.pi * 1.5 * t)  # 2 s, ±3 mm, 1.5 Hz
        rig.play_setpoints(points, period_s)
        wait_until(lambda: rig.setpoint_progress().state == "DONE", 6.0, "DONE")
        progress = rig.setpoint_progress()
        assert progress.points_played == progress.points_sent == len(points)
        assert rig.faults == [], rig.faults
        voltage = np.array([s.stack_voltage_v for s in samples[-500:]])
        reference = np.array([s.displacement_setpoint_m for s in samples])
        assert voltage.mean() == pytest.approx(30.0, abs=0.3)
        assert np.nanmax(reference) == pytest.approx(0.003, abs=2e-5) and not np.isnan(reference).any()
        assert control(cmd="truth")["truth"]["reference_m"] == pytest.approx(round(points[-1], 5), abs=1e-5)
    finally:
        rig.close()
