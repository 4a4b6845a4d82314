"""Helpers for the rig tests: frame waiting, a scripted pty peer, an amplifier-wire responder, a
RIG_STATUS beacon. (A module of its own, not conftest, so it can be imported by name.)"""

from __future__ import annotations

import contextlib
import os
import threading
import time

import can


def wait_until(predicate, timeout_s: float = 3.0, what: str = "condition") -> None:
    """Poll ``predicate`` every 5 ms until it holds; AssertionError naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} not met within {timeout_s} s")
        time.sleep(0.005)


def recv_id(bus: can.BusABC, arbitration_id: int, timeout_s: float = 1.0) -> can.Message:
    """Next frame with ``arbitration_id`` (other traffic such as heartbeats is skipped)."""
    deadline = time.monotonic() + timeout_s
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise AssertionError(f"no frame 0x{arbitration_id:03X} within {timeout_s} s")
        message = bus.recv(timeout=remaining)
        if message is not None and message.arbitration_id == arbitration_id and not message.is_error_frame:
            return message


def read_chunk(fd: int) -> bytes | None:
    """Up to 256 bytes from a pty master, or None once the peer has closed it (EOF or EIO)."""
    try:
        chunk = os.read(fd, 256)
    except OSError:
        return None
    return chunk or None


class ScriptedSerialPeer:
    """The far end of a real pty: answers each received line from a script of (expected, reply).

    ``received`` collects the raw bytes of every line the host wrote (terminator included)."""

    def __init__(self, script: list[tuple[bytes, bytes | None]]) -> None:
        self.master_fd, self._slave_fd = os.openpty()
        self.port = os.ttyname(self._slave_fd)  # pyserial opens the slave by path; ours stays open so
        # the master does not see a hang-up (EIO) before the host has opened it
        self.script = list(script)
        self.received: list[bytes] = []
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._closed = False

    def start(self) -> ScriptedSerialPeer:
        self._thread.start()
        return self

    def _run(self) -> None:
        buffer = b""
        for _expected, reply in self.script:
            while b"\n" not in buffer:
                chunk = read_chunk(self.master_fd)
                if chunk is None:
                    return
                buffer += chunk
            line, buffer = buffer.split(b"\n", 1)
            self.received.append(line + b"\n")
            if reply is None:  # scripted silence / disconnect
                return
            os.write(self.master_fd, reply)

    def join(self, timeout_s: float = 2.0) -> None:
        self._thread.join(timeout_s)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            os.close(self.master_fd)
            os.close(self._slave_fd)


class AmplifierResponder:
    """A pty peer that answers the amplifier protocol generically and records every line it got.

    It is the test's stand-in for the amplifier's wire (not a simulation): set commands get ``OK``,
    queries a fixed value. ``silent = True`` makes it stop answering (a disconnect)."""

    REPLIES = {"*IDN?": "PZDRIG,PZA-150,TEST,0.0", "STAT?": "0", "MEAS:VOLT?": "0.0", "MEAS:CURR?": "0.0",
               "FAULT?": '0,"No fault"', "OUTP?": "0", "VOLT?": "0.0", "SLEW?": "1000.0"}

    def __init__(self) -> None:
        self.master_fd, self._slave_fd = os.openpty()
        self.port = os.ttyname(self._slave_fd)
        self.lines: list[str] = []
        self.silent = False
        self.replies = dict(self.REPLIES)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        buffer = b""
        while True:
            chunk = read_chunk(self.master_fd)
            if chunk is None:
                return
            buffer += chunk
            while b"\n" in buffer:
                raw, buffer = buffer.split(b"\n", 1)
                line = raw.decode()
                self.lines.append(line)
                if self.silent:
                    continue
                reply = self.replies.get(line, "OK")
                try:
                    os.write(self.master_fd, (reply + "\n").encode())
                except OSError:
                    return

    def close(self) -> None:
        for fd in (self.master_fd, self._slave_fd):
            with contextlib.suppress(OSError):
                os.close(fd)


class StatusBeacon:
    """Sends RIG_STATUS every 50 ms from the test's bus, like the rig controller would (state ENABLED_HOLD)."""

    def __init__(self, bus: can.BusABC, data: bytes = bytes.fromhex("0100000034082909")) -> None:
        self.bus, self.data = bus, data
        self.running = threading.Event()
        self.running.set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            if self.running.is_set():
                self.bus.send(can.Message(arbitration_id=0x200, data=self.data, is_extended_id=False))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)


def standalone_rig_config(info: dict, sample_rate_hz: float):
    """The RigConfig that points pzdrig at a standalone ``pzdrig sim-rig`` (its start-up JSON line ``info``):
    socketcand for CAN, the printed pty for the amplifier, stale checks at 0.5 s."""
    from pzdrig.rig.config import CanConfig, RigConfig, RigLimits

    cand = info["socketcand"]
    return RigConfig(can=CanConfig(interface="socketcand", channel=cand["channel"],
                                   extra={"host": cand["host"], "port": cand["port"], "tcp_tune": True}),
                     amplifier_url=info["amplifier_pty"], sample_rate_hz=sample_rate_hz,
                     limits=RigLimits(stale_sample_min_s=0.5, status_timeout_s=0.5))
