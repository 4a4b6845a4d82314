"""The standalone sim process (`pzdrig sim-rig`) over socketcand (python-can's client) and its pty."""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time

import can
import numpy as np
import pytest
import serial
from pzdrig.rig.sim.launcher import SimRigProcess
from sim_helpers import HostBus, counters, of

logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)


@pytest.fixture(scope="module")
def standalone():
    try:
        sim = SimRigProcess(seed=5)
    except (TimeoutError, RuntimeError) as exc:
        pytest.fail(str(exc))
    yield sim.endpoints
    assert sim.stop() == 0, sim.stderr_text


class Control:
    def __init__(self, info: dict) -> None:
        self.sock = socket.create_connection((info["control"]["host"], info["control"]["port"]), timeout=5)
        self.file = self.sock.makefile("rw")

    def __call__(self, **request) -> dict:
        self.file.write(json.dumps(request) + "\n")
        self.file.flush()
        return json.loads(self.file.readline())

    def close(self) -> None:
        self.sock.close()


def socketcand_bus(info: dict) -> can.BusABC:
    s = info["socketcand"]
    return can.Bus(interface="socketcand", host=s["host"], port=s["port"], channel=s["channel"])


@pytest.fixture
def control(standalone):
    c = Control(standalone)
    c(cmd="clear")
    yield c
    c(cmd="clear")
    c.close()


@pytest.fixture
def client(standalone):
    bus = socketcand_bus(standalone)
    host = HostBus(bus)
    host.send("HYDRAULICS_CMD", hydraulics_enable=0, hydraulics_key=0)  # clear whatever the last test latched
    yield host
    host.stop_heartbeat()
    host.send("HYDRAULICS_CMD", hydraulics_enable=0, hydraulics_key=0)
    bus.shutdown()


def test_startup_line_names_the_endpoints(standalone):
    assert standalone["socketcand"]["channel"] == "can0"
    assert standalone["socketcand"]["host"] == "127.0.0.1" and standalone["socketcand"]["port"] > 0
    assert os.path.exists(standalone["amplifier_pty"]) and standalone["amplifier_pty"].startswith("/dev/pts/")


def test_5khz_stream_over_socketcand_and_control_channel_faults(client, control):
    client.start_heartbeat()
    client.enable_and_run(rate_hz=5000)
    warm = client.collect(0.3)
    frames = client.collect(1.0)
    c = counters(frames)
    assert len(c) > 4000 and np.all(np.diff(c) % 65536 == 1)
    t = np.array([f.time_s for f in of(frames, "SAMPLE")])
    assert np.polyfit(t - t[0], np.arange(len(c)), 1)[0] == pytest.approx(5000.0, rel=0.01)
    status = of(frames, "RIG_STATUS")[-1].signals
    assert status["rig_state"] == "RUNNING", (status, [f.signals for f in of(warm + frames, "FAULT")])

    assert control(cmd="set", fault="drop_frames", params={"rate": 0.3})["ok"]
    assert control(cmd="active")["faults"] == {"drop_frames": {"rate": 0.3, "messages": "sample"}}
    client.drain()
    d = np.diff(counters(client.collect(0.5))) % 65536
    assert 0.2 < 1 - len(d) / np.sum(d) < 0.4
    bad = control(cmd="set", fault="drop_frames", params={"rate": 3})
    assert not bad["ok"] and "rate=3" in bad["error"]
    control(cmd="clear", fault="drop_frames")
    control(cmd="set", fault="error_frames", params={"rate_hz": 50})
    frames = client.collect(0.3)
    assert len(of(frames, "ERROR_FRAME")) >= 5  # "< error ... >" lines reach python-can as error frames


FEEDER = textwrap.dedent(
    """
    import sys, time, can
    from pzdrig.rig.protocol.dbc import load_database
    db = load_database()
    bus = can.Bus(interface="socketcand", host=sys.argv[1], port=int(sys.argv[2]), channel="can0")
    def send(name, **s):
        m = db.get_message_by_name(name)
        bus.send(can.Message(arbitration_id=m.frame_id, data=m.encode(s), is_extended_id=False))
    send("HEARTBEAT", heartbeat_counter=0, host_state=1)
    send("HYDRAULICS_CMD", hydraulics_enable=1, hydraulics_key=0x5A)
    send("SAMPLE_CONFIG", sample_rate_hz=1000, stream_enable=1, monitor_enable=0)
    send("WAVEFORM_CMD", waveform_mode=1, amplitude_mm=20, frequency_hz=1, offset_mm=0, cycles=0)
    k = 1
    print("feeding", flush=True)
    while True:
        time.sleep(0.02)
        send("HEARTBEAT", heartbeat_counter=k % 256, host_state=1)
        k += 1
    """
)


def test_watchdog_makes_rig_safe_when_heartbeat_process_is_killed(standalone, client, control):
    s = standalone["socketcand"]
    feeder = subprocess.Popen(
        [sys.executable, "-c", FEEDER, s["host"], str(s["port"])], stdout=subprocess.PIPE, text=True
    )
    try:
        assert feeder.stdout.readline().strip() == "feeding"
        frames = client.collect(
            5.0, until=lambda f: f.name == "RIG_STATUS" and f.signals["rig_state"] == "RUNNING"
        )
        assert of(frames, "HEARTBEAT"), "the monitor should see the feeder's heartbeats on the bus"
        before = client.collect(0.5)
        feeder.send_signal(signal.SIGKILL)
        feeder.wait(timeout=5)
        frames = client.collect(1.0, until=lambda f: f.name == "FAULT")
    finally:
        if feeder.poll() is None:
            feeder.kill()
    heartbeats = of(before + frames, "HEARTBEAT")
    fault = of(frames, "FAULT")
    assert fault and fault[0].signals["fault_code"] == "HEARTBEAT_LOST"
    assert fault[0].signals["fault_action"] == "RAMP_TO_NEUTRAL"
    last_hb = heartbeats[-1].time_s  # both stamped by the sim when they hit its bus
    assert fault[0].time_s - last_hb <= 0.100 + 0.020, fault[0].time_s - last_hb
    truth = control(cmd="truth")["truth"]
    assert truth["rig_state"] == 4 and truth["mode"] == 2  # FAULT, ramping to neutral
    status = of(client.collect(0.3), "RIG_STATUS")[-1].signals
    assert status["rig_state"] == "FAULT"


def test_amplifier_on_the_pty_drops_to_zero_when_the_line_closes(standalone, control):
    port = serial.serial_for_url(standalone["amplifier_pty"], baudrate=115200, timeout=1.0)

    def query(line: str) -> str:
        port.write((line + "\n").encode())
        return port.readline().decode().strip()

    assert query("*IDN?").startswith("PZDRIG,PZA-150,")
    assert query("VOLT 80") == "OK" and query("OUTP ON") == "OK"
    time.sleep(0.05)
    assert float(query("MEAS:VOLT?")) == pytest.approx(80.0, abs=0.1)
    port.close()
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline and abs(control(cmd="truth")["truth"]["amplifier_voltage_v"]) > 0.01:
        time.sleep(0.01)
    assert abs(control(cmd="truth")["truth"]["amplifier_voltage_v"]) <= 0.01
    port = serial.serial_for_url(standalone["amplifier_pty"], baudrate=115200, timeout=1.0)
    assert query("OUTP?") == "0"  # the pty can be reopened; the amplifier came back off
    control(cmd="set", fault="amplifier_disconnect")
    port.write(b"*IDN?\n")
    assert port.readline() == b""
    control(cmd="clear", fault="amplifier_disconnect")
    port.close()


def test_socketcand_wire_format(standalone):
    """Byte-exact handshake and frame lines, as linux-can/socketcand sends them in raw mode."""
    import re

    s = standalone["socketcand"]
    with socket.create_connection((s["host"], s["port"]), timeout=5) as sock:
        assert sock.recv(256) == b"< hi >"
        sock.sendall(b"< open can7 >")
        assert sock.recv(256) == b"< error could not open bus >"
        sock.sendall(b"< open can0 >")
        assert sock.recv(256) == b"< ok >"
        sock.sendall(b"< rawmode >")
        assert sock.recv(256) == b"< ok >"  # alone: frames start only after the handshake gap
        sock.sendall(b"< send 111 4 e8 3 1 0 >")  # SAMPLE_CONFIG 1000 Hz, stream on
        sock.sendall(b"< send 111 3 e8 3 >")  # length 3 but 2 bytes given: logged and ignored
        data = b""
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and (b"< frame 180 " not in data or b"< frame 200 " not in data):
            data += sock.recv(4096)
        text = data.decode("ascii")
        assert "< error" not in text
        frames = re.findall(r"< frame ([0-9A-F]{3}) (\d+\.\d{6}) ([0-9A-F]*) >", text)
        assert {"180", "200"} <= {f[0] for f in frames}
        assert all(len(f[2]) == 16 for f in frames if f[0] == "180")  # 8 data bytes, no separators
        assert abs(float(frames[-1][1]) - time.time()) < 5.0  # wall-clock timestamps
        sock.sendall(b"< send 111 4 e8 3 0 0 >")  # stream off again
