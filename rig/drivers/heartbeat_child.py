"""The heartbeat sender as a process of its own: ``python -m pzdrig.rig.drivers.heartbeat_child``.

It shares no GIL with the host (web server, CAN reader, storage), so a host thread holding the GIL
or descheduled while holding it cannot stretch the heartbeat. It still only beats while the host is
alive: the host feeds it through its stdin pipe.

stdin, first line: JSON ``{"bus_kwargs": {...}, "period_s": 0.02, "host_timeout_s": 0.25,
"rt_priority": 10}``; then raw bytes, each one a feed carrying the host state (0 idle, 1 running, 2 fault).
stdout: one JSON object a line: ``{"scheduling": text}`` (the policy it got), ``{"ready": true}``
after the first heartbeat was sent,
``{"max_interval_s": x}`` whenever the longest interval between two sends grows by >= 1 ms,
``{"fault": "BUS_ERROR", "reason": ...}`` on a failed send (once until a send succeeds again),
``{"exit": reason}`` before it stops by itself.

It stops sending, and exits, when

- stdin reaches EOF: the host closed the pipe (orderly stop, exit 0) or the host process died;
- no feed arrived for ``host_timeout_s`` (the host is stalled or its supervisor is dead; exit 3).

Either way the rig controller's watchdog trips 0.1 s after the last heartbeat.

With ``rt_priority`` > 0 it asks for SCHED_FIFO at that priority (needs CAP_SYS_NICE or an rtprio
limit, ``ulimit -r``): on 2 cores at load average 5-7 a normally scheduled process waited up to
110-230 ms for a CPU, a SCHED_FIFO one at most 0.3 ms past its 20 ms period (``rig/README.md``). It
sleeps in ``select`` between heartbeats (< 0.1 % of a core), and the kernel's RT throttling caps any
real-time process at 95 % of a CPU. If refused, it runs normally scheduled and says so.

It only sends, so it asks for no traffic: on socketcand it stays in BCM mode (``SocketcandSender``;
python-can's client always switches to raw mode, which would stream every 5 kHz frame to it), on
other interfaces its receive filter accepts no frame.
"""

from __future__ import annotations

import json
import os
import select
import socket
import sys
import time
from typing import IO

import can
from can.interfaces.socketcand.socketcand import convert_can_message_to_ascii_message
from pzdrig.rig.protocol.dbc import load_database

EXIT_HOST_STALLED = 3
EXIT_BUS_FAILED = 4
MAX_INTERVAL_REPORT_STEP_S = 0.001
"""A new longest interval is reported when it exceeds the last reported one by this much, s."""
ACCEPT_NOTHING = [{"can_id": 0x1FFFFFFF, "can_mask": 0x1FFFFFFF, "extended": True}]
"""A receive filter that passes only extended id 0x1FFFFFFF (no pzdrig frame)."""


class SocketcandSender:
    """A send-only socketcand client: ``< open channel >`` and then ``< send ... >`` in BCM mode, where
    the server streams nothing to it (no subscriptions). Frames are formatted by python-can."""

    def __init__(self, channel: str, host: str, port: int, connect_timeout_s: float = 10.0, **_: object) -> None:
        self.channel_info = f"socketcand (send only) on {channel}@{host}:{port}"
        self._sock = socket.create_connection((host, port), timeout=connect_timeout_s)
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._expect("< hi >")
        self._sock.sendall(f"< open {channel} >".encode("ascii"))
        self._expect("< ok >")

    def _expect(self, reply: str) -> None:
        received = b""
        while not received.rstrip().endswith(b">"):
            chunk = self._sock.recv(256)
            if not chunk:
                break
            received += chunk
        if received.decode("ascii", errors="replace").strip() != reply:
            raise can.CanInitializationError(f"socketcand answered {received!r}, expected {reply!r}")

    def send(self, message: can.Message, timeout: float | None = None) -> None:
        try:
            while select.select([self._sock], [], [], 0.0)[0]:  # discard what the server said (nothing
                if not self._sock.recv(4096):                     # is expected in BCM mode)
                    raise can.CanOperationError("socketcand server closed the connection")
            self._sock.settimeout(timeout)
            self._sock.sendall(convert_can_message_to_ascii_message(message).encode("ascii"))
        except OSError as exc:
            raise can.CanOperationError(f"socketcand connection failed: {exc}") from exc

    def shutdown(self) -> None:
        self._sock.close()


def open_sender(bus_kwargs: dict) -> SocketcandSender | can.BusABC:
    """A send-only handle on the configured bus (see the module docstring)."""
    if bus_kwargs.get("interface") == "socketcand":
        return SocketcandSender(**{k: v for k, v in bus_kwargs.items() if k != "interface"})
    return can.Bus(**bus_kwargs, can_filters=ACCEPT_NOTHING)


def set_scheduling(rt_priority: int) -> str:
    """SCHED_FIFO at ``rt_priority`` (0: leave the normal policy); returns what the process got."""
    if rt_priority <= 0:
        return "normal (rt_priority 0)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
    except OSError as exc:
        return f"normal: SCHED_FIFO {rt_priority} refused ({exc}; needs CAP_SYS_NICE or ulimit -r >= {rt_priority})"
    return f"SCHED_FIFO {rt_priority}"


def _emit(out: IO[str], **fields: object) -> None:
    out.write(json.dumps(fields) + "\n")
    out.flush()


def run(config: dict, feed_fd: int, out: IO[str]) -> int:
    """Send HEARTBEAT every ``period_s`` while fed; returns the exit code."""
    period = float(config["period_s"])
    host_timeout = float(config["host_timeout_s"])
    message = load_database().get_message_by_name("HEARTBEAT")
    _emit(out, scheduling=set_scheduling(int(config.get("rt_priority", 0))))
    try:
        bus = open_sender(config["bus_kwargs"])
    except Exception as exc:  # noqa: BLE001 - reported to the host, which refuses to connect
        _emit(out, exit=f"cannot open CAN bus with {config['bus_kwargs']}: {type(exc).__name__}: {exc}")
        return EXIT_BUS_FAILED
    host_state, counter = 0, 0
    last_feed = time.monotonic()
    next_time = last_feed
    last_sent: float | None = None
    max_interval = reported_max = 0.0
    send_failed = ready = False
    try:
        while True:
            wait = next_time - time.monotonic()
            readable, _, _ = select.select([feed_fd], [], [], max(wait, 0.0))
            if readable:
                data = os.read(feed_fd, 4096)
                if not data:
                    return 0  # EOF: the host closed the pipe or died; no heartbeat without it
                host_state, last_feed = data[-1], time.monotonic()
                if time.monotonic() < next_time:
                    continue
            now = time.monotonic()
            if now - last_feed > host_timeout:
                _emit(out, exit=f"host stalled: no feed for {now - last_feed:.3f} s "
                                f"(limit host_timeout_s = {host_timeout} s)")
                return EXIT_HOST_STALLED
            frame = can.Message(arbitration_id=message.frame_id, is_extended_id=False,
                                data=message.encode({"heartbeat_counter": counter, "host_state": host_state}))
            try:
                bus.send(frame, timeout=period)
                sent = time.monotonic()
                if last_sent is not None:
                    max_interval = max(max_interval, sent - last_sent)
                last_sent, send_failed = sent, False
                if not ready:
                    ready = True
                    _emit(out, ready=True)
                if max_interval >= reported_max + MAX_INTERVAL_REPORT_STEP_S:
                    reported_max = max_interval
                    _emit(out, max_interval_s=max_interval)
            except can.CanError as exc:
                if not send_failed:
                    _emit(out, fault="BUS_ERROR", reason=f"heartbeat send failed: {exc}")
                send_failed = True
            counter = (counter + 1) & 0xFF
            next_time += period
            if next_time < time.monotonic() - period:  # far behind (process starved): resynchronise
                next_time = time.monotonic()
    finally:
        bus.shutdown()


def read_line(fd: int) -> bytes:
    """One line from ``fd`` byte by byte (a buffered reader would swallow the feeds after it)."""
    line = b""
    while not line.endswith(b"\n"):
        byte = os.read(fd, 1)
        if not byte:
            break
        line += byte
    return line


def main() -> int:
    feed_fd = sys.stdin.fileno()
    return run(json.loads(read_line(feed_fd)), feed_fd, sys.stdout)


if __name__ == "__main__":
    sys.exit(main())
