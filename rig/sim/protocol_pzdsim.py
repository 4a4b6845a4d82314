"""pyserial URL handler ``pzdsim://<instance>``: an in-process serial port to a simulated amplifier.

Registered by importing ``rig.sim`` (which appends ``rig.sim`` to ``serial.protocol_handler_packages``),
so ``serial.serial_for_url("pzdsim://<instance>")`` reaches the amplifier of a running
``SimulatedRig``. Real byte streams both ways; closing the port hangs up the line (0 V, OFF).
"""

from __future__ import annotations

import threading
import urllib.parse

import serial
from pzdrig.rig.sim.amplifier_device import LineEndpoint, lookup_endpoint
from serial.serialutil import PortNotOpenError, SerialBase, SerialException, Timeout


class Serial(SerialBase):
    """A pyserial port whose far end is a ``LineEndpoint``."""

    def open(self) -> None:
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        if self.is_open:
            raise SerialException("Port is already open.")
        name = self._parse(self._port)
        endpoint = lookup_endpoint(name)
        if endpoint is None:
            raise SerialException(
                f"pzdsim: no simulated amplifier named {name!r} is running (url {self._port!r})"
            )
        self._endpoint: LineEndpoint = endpoint
        self._rx = bytearray()
        self._cond = threading.Condition()
        self.is_open = True

    @staticmethod
    def _parse(url: str) -> str:
        parts = urllib.parse.urlsplit(url)
        if parts.scheme != "pzdsim" or not parts.netloc:
            raise SerialException(f"expected a URL of the form pzdsim://<instance>, got {url!r}")
        return parts.netloc

    def _reconfigure_port(self) -> None:
        """Baud rate, parity etc. have no effect on an in-process line."""

    def close(self) -> None:
        if self.is_open:
            self.is_open = False
            self._endpoint.hangup()
            with self._cond:
                self._cond.notify_all()

    def from_url(self, url: str) -> str:
        self._parse(url)
        return url

    @property
    def in_waiting(self) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        with self._cond:
            return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        if not self.is_open:
            raise PortNotOpenError()
        timeout = Timeout(self._timeout)
        with self._cond:
            while len(self._rx) < size and self.is_open:
                if timeout.expired():
                    break
                remaining = timeout.time_left()
                self._cond.wait(None if remaining is None else max(remaining, 0.0))
            data = bytes(self._rx[:size])
            del self._rx[:size]
        return data

    def write(self, data: bytes) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        data = serial.to_bytes(data)
        reply = self._endpoint.feed(data)
        if reply:
            with self._cond:
                self._rx += reply
                self._cond.notify_all()
        return len(data)

    def flush(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()

    def reset_input_buffer(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()
        with self._cond:
            self._rx.clear()

    def reset_output_buffer(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()

    # modem lines: always "connected"
    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True
