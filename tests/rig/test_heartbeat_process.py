"""The heartbeat as a child process (``rig.drivers.heartbeat``) against ``pzdrig sim-rig`` over
socketcand: it beats while fed, its death is fault HEARTBEAT_DEAD with a reason and the rig goes
safe, a stalled host (no feed) or a dead host (pipe EOF) stops it, and the rig's watchdog trips."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import can
import pytest
from pzdrig.rig.drivers.heartbeat import HEARTBEAT_DEAD, HeartbeatProcess, wants_process
from pzdrig.rig.rig import Rig
from rig_helpers import standalone_rig_config
from test_standalone_host import standalone, wait_until  # noqa: F401 - the fixture

HEARTBEAT_ID = 0x100
ROOT = Path(__file__).resolve().parents[2]


def bus_kwargs(info: dict) -> dict:
    cand = info["socketcand"]
    return {"interface": "socketcand", "channel": cand["channel"], "host": cand["host"], "port": cand["port"]}


def heartbeat_times(bus: can.BusABC, duration_s: float) -> list[float]:
    """Reception times (time.monotonic()) of the HEARTBEAT frames seen on ``bus`` for ``duration_s``."""
    times = []
    deadline = time.monotonic() + duration_s
    while (remaining := deadline - time.monotonic()) > 0:
        message = bus.recv(timeout=remaining)
        if message is not None and message.arbitration_id == HEARTBEAT_ID:
            times.append(time.monotonic())
    return times


def pid_gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except FileNotFoundError:
        return True
    return state in ("Z", "X")  # exited (a zombie not yet reaped by its new parent counts as gone)


def test_auto_mode_uses_a_process_only_where_a_second_handle_is_possible():
    assert wants_process("socketcand", None) and wants_process("socketcan", None)
    assert not wants_process("virtual", None) and not wants_process(None, None)
    assert not wants_process("socketcand", False) and wants_process("virtual", True)


def test_fed_process_beats_and_a_host_without_feed_stops_it(standalone):  # noqa: F811
    info, _ = standalone
    faults = []
    heartbeat = HeartbeatProcess(bus_kwargs(info), period_s=0.02, host_timeout_s=0.3,
                                 on_fault=lambda *fault: faults.append(fault), rt_priority=5)
    monitor = can.Bus(**bus_kwargs(info))
    try:
        heartbeat.start()
        # real-time where the system allows it, else normal scheduling and the reason (never silent)
        if heartbeat.scheduling == "SCHED_FIFO 5":
            assert os.sched_getscheduler(heartbeat.pid) == os.SCHED_FIFO
            assert os.sched_getparam(heartbeat.pid).sched_priority == 5
        else:
            assert heartbeat.scheduling.startswith("normal: SCHED_FIFO 5 refused")
            assert os.sched_getscheduler(heartbeat.pid) == os.SCHED_OTHER
        started = time.monotonic()
        times = []
        while time.monotonic() - started < 1.0:  # fed like the Rig's supervisor does
            heartbeat.feed(1)
            times += heartbeat_times(monitor, 0.005)
        assert len(times) >= 35, f"{len(times)} heartbeats in 1 s at 20 ms"
        assert heartbeat.alive and faults == []
        assert 0.0 < heartbeat.max_interval_s < 0.1
        # the host stops feeding (stalled): the process stops beating after host_timeout_s and says why
        last_feed = time.monotonic()
        after = heartbeat_times(monitor, 1.0)
        assert after and after[-1] - last_feed < 0.3 + 0.1
        wait_until(lambda: faults, 2.0, "HEARTBEAT_DEAD reported")
        code, reason, _ = faults[0]
        assert code == HEARTBEAT_DEAD
        assert "host stalled" in reason and "host_timeout_s = 0.3 s" in reason and "exit code 3" in reason
        assert not heartbeat.alive
    finally:
        heartbeat.stop()
        monitor.shutdown()


def test_orderly_stop_ends_the_heartbeat_without_a_fault(standalone):  # noqa: F811
    info, _ = standalone
    faults = []
    heartbeat = HeartbeatProcess(bus_kwargs(info), on_fault=lambda *fault: faults.append(fault))
    monitor = can.Bus(**bus_kwargs(info))
    try:
        heartbeat.start()
        pid = heartbeat.pid
        assert heartbeat.scheduling == "normal (rt_priority 0)"
        assert os.sched_getscheduler(pid) == os.SCHED_OTHER
        heartbeat.stop()
        stopped = time.monotonic()
        assert pid_gone(pid)
        late = [t for t in heartbeat_times(monitor, 0.5) if t > stopped + 0.05]
        assert late == [] and faults == [] and not heartbeat.alive
    finally:
        monitor.shutdown()


def test_host_process_killed_stops_the_heartbeat_process(standalone, tmp_path):  # noqa: F811
    info, _ = standalone
    script = tmp_path / "host.py"
    script.write_text(textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(ROOT)!r})
        from pzdrig.rig.drivers.heartbeat import HeartbeatProcess
        heartbeat = HeartbeatProcess({bus_kwargs(info)!r}, host_timeout_s=5.0)
        heartbeat.start()
        print(heartbeat.pid, flush=True)
        while True:
            heartbeat.feed(1)
            time.sleep(0.005)
    """))
    host = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        child_pid = int(host.stdout.readline())
        assert not pid_gone(child_pid)
        os.kill(host.pid, signal.SIGKILL)
        host.wait()
        killed = time.monotonic()
        # well before host_timeout_s = 5 s (a loaded machine only stretches it): the closed pipe (EOF)
        wait_until(lambda: pid_gone(child_pid), 3.0, "heartbeat process gone after its host died")
        assert time.monotonic() - killed < 3.0
    finally:
        if host.poll() is None:
            host.kill()
            host.wait()


def test_killed_heartbeat_process_is_a_fault_and_the_rig_goes_safe(standalone):  # noqa: F811
    info, control = standalone
    config = standalone_rig_config(info, 1000)
    rig = Rig.from_config(config)
    rig.connect()
    try:
        health = rig.link_health()
        assert health["heartbeat_mode"] == "process" and health["heartbeat_alive"]
        assert health["heartbeat_scheduling"].startswith(("SCHED_FIFO 10", "normal: SCHED_FIFO 10 refused"))
        rig.enable_hydraulics()
        wait_until(lambda: rig.status().state == "ENABLED_HOLD")
        rig.set_voltage(40.0)
        rig.wait_voltage_settled(0.5, 2.0)
        rig.start_sine(0.005, 1.0)
        wait_until(lambda: rig.status().state == "RUNNING")
        time.sleep(0.5)
        assert rig.faults == []
        assert rig.heartbeat_max_interval_s < 0.1

        pid = health["heartbeat_pid"]
        os.kill(pid, signal.SIGKILL)
        wait_until(lambda: any(f.code == "HEARTBEAT_DEAD" for f in rig.faults), 2.0, "HEARTBEAT_DEAD")
        fault = next(f for f in rig.faults if f.code == "HEARTBEAT_DEAD")
        assert f"heartbeat process {pid} ended (signal SIGKILL)" in fault.reason
        wait_until(lambda: rig.status().state == "FAULT", 2.0, "rig in FAULT")
        wait_until(lambda: abs(control(cmd="truth")["truth"]["amplifier_voltage_v"]) < 0.5, 3.0, "amplifier 0 V")
        wait_until(lambda: abs(control(cmd="truth")["truth"]["velocity_m_s"]) < 2e-3, 3.0, "actuator still")
        assert not rig.link_health()["heartbeat_alive"]
        with pytest.raises(Exception, match="faults latched"):
            rig.start_sine(0.005, 1.0)

        rig.reset_faults()  # restarts the heartbeat process
        health = rig.link_health()
        assert health["heartbeat_alive"] and health["heartbeat_pid"] not in (None, pid)
        assert rig.faults == []
        rig.enable_hydraulics()
        wait_until(lambda: rig.status().state == "ENABLED_HOLD", 3.0, "re-enabled after the reset")
    finally:
        rig.close()
    assert pid_gone(health["heartbeat_pid"])
    assert [f.code for f in rig.faults if f.code == "HEARTBEAT_DEAD"] == []  # close() is an orderly stop


def test_sim_socketcand_streams_nothing_to_a_bcm_mode_client(standalone):  # noqa: F811
    info, _ = standalone
    cand = info["socketcand"]
    with socket.create_connection((cand["host"], cand["port"]), timeout=5) as sock:
        assert sock.recv(64) == b"< hi >"
        sock.sendall(f"< open {cand['channel']} >".encode())
        assert sock.recv(64) == b"< ok >"
        sock.settimeout(0.5)  # RIG_STATUS runs at 20 Hz: a raw-mode client would have 10 frames by now
        with pytest.raises(TimeoutError):
            sock.recv(64)
        sock.sendall(b"< rawmode >")
        sock.settimeout(2.0)
        assert sock.recv(64) == b"< ok >"
        assert b"< frame " in sock.recv(4096)  # raw mode streams the bus


def test_a_bcm_mode_client_costs_the_sim_no_frame_copies():
    from can.interfaces import virtual
    from pzdrig.rig.sim.socketcand_server import SocketcandServer

    channel = f"pzdrig-test-bcm-{os.getpid()}"
    node = can.Bus(interface="virtual", channel=channel)  # the firmware's side of the bus
    server = SocketcandServer(channel, "127.0.0.1", 0).start()
    try:
        with socket.create_connection((server.host, server.port), timeout=5) as sock:
            assert sock.recv(64) == b"< hi >"
            sock.sendall(b"< open can0 >")
            assert sock.recv(64) == b"< ok >"
            wait_until(lambda: server.client_count == 1, 2.0, "session")
            assert len(virtual.channels[channel]) == 1  # only the node's queue: nothing is copied for the client
            sock.sendall(b"< send 100 2 7 1 >")
            frame = node.recv(2.0)
            assert frame is not None and frame.arbitration_id == 0x100 and bytes(frame.data) == b"\x07\x01"
            sock.sendall(b"< rawmode >")
            assert sock.recv(64) == b"< ok >"
            assert len(virtual.channels[channel]) == 2  # raw mode: the client's queue receives the bus
        wait_until(lambda: server.client_count == 0, 2.0, "session closed")  # (and its bus shut down cleanly)
        assert len(virtual.channels[channel]) == 1
        with socket.create_connection((server.host, server.port), timeout=5) as sock:  # a BCM client leaving
            assert sock.recv(64) == b"< hi >"
            sock.sendall(b"< open can0 >")
            assert sock.recv(64) == b"< ok >"
        wait_until(lambda: server.client_count == 0, 2.0, "BCM session closed")
        assert len(virtual.channels[channel]) == 1
    finally:
        server.stop()
        node.shutdown()
