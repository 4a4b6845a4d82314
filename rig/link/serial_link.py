"""SerialLink: one line-oriented serial connection over any pyserial URL.

``serial.serial_for_url`` opens real ports (/dev/ttyUSB0, COM3), ptys (/dev/pts/N), ``loop://``,
``socket://host:port`` and any registered in-process URL handler. Each ``query`` writes one line and
reads exactly one reply line. A closed, vanished or silent port raises ``SerialLinkLost`` and is
reported once per loss as fault ``AMPLIFIER_LOST``.
"""

from __future__ import annotations

import contextlib
import threading
import time

import serial
from pzdrig.rig.link.errors import FaultCallback, LinkError, SerialLinkLost, ignore_fault

try:
    from termios import error as _TermiosError  # pyserial's POSIX port lets it escape on a hung-up pty
except ImportError:  # pragma: no cover - Windows
    class _TermiosError(Exception):
        pass

_PORT_ERRORS = (serial.SerialException, OSError, _TermiosError)


AMPLIFIER_LOST = "AMPLIFIER_LOST"


class SerialLink:
    """Line I/O with timeout over ``serial.serial_for_url(url)``; thread-safe (one query at a time)."""

    def __init__(
        self,
        url: str,
        *,
        baudrate: int = 115_200,
        timeout_s: float = 0.5,
        terminator: str = "\n",
        on_fault: FaultCallback = ignore_fault,
    ) -> None:
        self.url = url
        self.baudrate = baudrate
        self.timeout_s = timeout_s
        self.terminator = terminator
        self.on_fault = on_fault
        self._port: serial.SerialBase | None = None
        self._lock = threading.RLock()
        self._lost_reported = False

    # -- lifecycle -------------------------------------------------------------------------------
    def open(self) -> None:
        """Open the port (idempotent). Raises SerialLinkLost naming the URL if it cannot be opened."""
        with self._lock:
            if self._port is not None and self._port.is_open:
                return
            try:
                self._port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=self.timeout_s,
                                                   write_timeout=self.timeout_s)
            except (serial.SerialException, OSError, ValueError) as exc:
                raise SerialLinkLost(f"cannot open amplifier port {self.url!r}: {exc}") from exc
            self._lost_reported = False

    def close(self) -> None:
        """Close the port (idempotent); the amplifier firmware drops to 0 V when its line hangs up."""
        with self._lock:
            port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(_PORT_ERRORS):
                port.close()

    @property
    def is_open(self) -> bool:
        port = self._port
        return port is not None and port.is_open

    # -- public I/O (over the private transport methods) -----------------------------------------
    def write_line(self, line: str) -> None:
        """Send one command line (the terminator is added)."""
        with self._lock:
            self._write_transport((line + self.terminator).encode("ascii"))

    def read_line(self) -> str:
        """Read one reply line without its terminator; SerialLinkLost on timeout."""
        with self._lock:
            return self._read_transport().decode("ascii", errors="replace").strip()

    def query(self, line: str) -> str:
        """Write ``line`` and return its one reply line. Stale input is discarded first."""
        with self._lock:
            self._discard_input()
            self.write_line(line)
            return self.read_line()

    # -- private transport -----------------------------------------------------------------------
    def _require_port(self) -> serial.SerialBase:
        port = self._port
        if port is None or not port.is_open:
            raise self._lost(f"amplifier port {self.url!r} is not open")
        return port

    def _discard_input(self) -> None:
        port = self._require_port()
        try:
            port.reset_input_buffer()
        except _PORT_ERRORS as exc:
            raise self._lost(f"amplifier port {self.url!r} failed: {exc}") from exc
        except NotImplementedError:
            pass

    def _write_transport(self, data: bytes) -> None:
        port = self._require_port()
        try:
            port.write(data)
            port.flush()
        except _PORT_ERRORS as exc:
            raise self._lost(f"amplifier port {self.url!r} write failed: {exc}") from exc

    def _read_transport(self) -> bytes:
        port = self._require_port()
        end = self.terminator.encode("ascii")
        started = time.monotonic()
        try:
            data = port.read_until(end)
        except (*_PORT_ERRORS, TypeError) as exc:
            # TypeError: pyserial's PosixSerial raises it when the fd vanishes under a blocking read
            raise self._lost(f"amplifier port {self.url!r} read failed: {exc}") from exc
        if not data.endswith(end):
            waited = time.monotonic() - started
            raise self._lost(
                f"no reply line from amplifier on {self.url!r} within {waited:.3f} s "
                f"(timeout {self.timeout_s:.3f} s; got {data!r})"
            )
        self._lost_reported = False
        return data[: -len(end)]

    def _lost(self, reason: str) -> SerialLinkLost:
        if not self._lost_reported:
            self._lost_reported = True
            with contextlib.suppress(Exception):  # a fault callback must not mask the loss
                self.on_fault(AMPLIFIER_LOST, reason, None)
        return SerialLinkLost(reason)


__all__ = ["SerialLink", "SerialLinkLost", "LinkError", "AMPLIFIER_LOST"]
