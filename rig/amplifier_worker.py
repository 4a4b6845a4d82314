"""AmplifierWorker: the amplifier's serial I/O off the CAN reader: 0 V on a trip, and the status poll.

Thread ``pzdrig-amplifier``: a zero request (``zero_soon()``, from a trip on any thread) is served
at once; otherwise every ``poll_period_s`` it asks ``STAT?`` (a latched amplifier fault is
AMPLIFIER_FAULT) and ``MEAS:VOLT?`` (cached in a ``VoltageCache``; beyond the limits by more than
``VOLTAGE_POLL_MARGIN_V`` is VOLTAGE_LIMIT), which also detects a silent or vanished amplifier
(``SerialLink`` reports AMPLIFIER_LOST). ``zero()`` is the one 0 V path for every thread: one at a
time, never re-entered; a failed zero closes the port (the amplifier firmware drops to 0 V on hang-up).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from pzdrig.rig.config import RigLimits
from pzdrig.rig.drivers.amplifier import PiezoAmplifier
from pzdrig.rig.interlocks import Interlocks
from pzdrig.rig.link.errors import LinkError
from pzdrig.rig.link.serial_link import SerialLink
from pzdrig.rig.protocol.amplifier_lines import AmplifierCommandError
from pzdrig.rig.records import FaultCode
from pzdrig.rig.voltage_cache import VoltageCache

VOLTAGE_POLL_MARGIN_V = 2.0
"""Measured voltage beyond the configured limits by more than this trips VOLTAGE_LIMIT, V."""


class AmplifierWorker:
    """Zeroing and polling of one amplifier; see the module docstring."""

    def __init__(self, amplifier: PiezoAmplifier, serial: SerialLink, interlocks: Interlocks,
                 limits: Callable[[], RigLimits], voltages: VoltageCache, poll_period_s: float,
                 closing: threading.Event) -> None:
        self.amplifier = amplifier
        self.serial = serial
        self.interlocks = interlocks
        self.limits = limits
        """The current host limits (they change with ``Rig.set_limits``)."""
        self.voltages = voltages
        self.poll_period_s = poll_period_s
        self.closing = closing
        self.setpoint_v = 0.0
        """The voltage setpoint last sent, V (0 after every successful zero)."""
        self.running = False
        self._zero_request = threading.Event()
        self._recovery = threading.RLock()  # a failed zero closes the port; reopen() opens it again
        self._zeroing = False  # re-entry guard: a failing zero reports AMPLIFIER_LOST, which trips again
        self._thread: threading.Thread | None = None

    # -- lifecycle -------------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="pzdrig-amplifier", daemon=True)
        self._thread.start()
        self.running = True

    def join(self, timeout_s: float = 2.0) -> None:
        """Wait for the thread to end (after ``closing`` was set)."""
        self.running = False
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=timeout_s)

    # -- zeroing ---------------------------------------------------------------------------------
    def zero(self) -> bool:
        """Amplifier 0 V + output off, now; False (port closed) if that failed or a zero is under way."""
        with self._recovery:
            if self._zeroing:
                return False
            self._zeroing = True
            try:
                errors = self.amplifier.zero()
            except Exception as exc:  # noqa: BLE001 - any failure closes the port below
                errors = [exc]
            finally:
                self._zeroing = False
            if errors:
                self.serial.close()
                return False
        self.setpoint_v = 0.0
        return True

    def zero_soon(self) -> None:
        """0 V from the worker thread while it runs (the caller never waits on serial I/O), else now
        if the port is open. (A port not open yet: ``Rig.connect()`` zeroes the amplifier when it opens
        it; a closed line means the amplifier firmware has dropped to 0 V by itself.)"""
        if self.running and not self.closing.is_set():
            self._zero_request.set()
        elif self.serial.is_open:
            self.zero()

    def reopen(self) -> None:
        """Drop a pending zero request and reopen a port a failed zero (or a loss) closed."""
        with self._recovery:
            self._zero_request.clear()
            if not self.serial.is_open:
                self.serial.open()

    # -- the thread ------------------------------------------------------------------------------
    def _run(self) -> None:
        while not self.closing.is_set():
            if self._zero_request.wait(self.poll_period_s):
                self._zero_request.clear()
                if self.serial.is_open:
                    self.zero()
                continue
            if self.closing.is_set() or not self.serial.is_open:
                continue
            try:
                self.poll()
            except AmplifierCommandError as exc:
                self.interlocks.report(FaultCode.AMPLIFIER_FAULT, f"amplifier poll failed: {exc}")
            except LinkError:
                pass  # SerialLink reported AMPLIFIER_LOST
            except Exception as exc:  # noqa: BLE001 - never silent
                self.interlocks.report(FaultCode.AMPLIFIER_FAULT, f"amplifier poll error: {type(exc).__name__}: {exc}")

    def poll(self) -> None:
        """One ``STAT?`` (+ ``FAULT?`` if latched) and ``MEAS:VOLT?`` round; faults are reported."""
        status = self.amplifier.status()
        if status.fault_latched:
            code, text = self.amplifier.fault()
            self.interlocks.report(FaultCode.AMPLIFIER_FAULT, f"amplifier fault {code}: {text!r} (STAT? = {status.bits})",
                                   float(code))
        asked = time.monotonic()
        measured = self.voltages.remember(self.amplifier.measured_voltage_v(), asked)
        limits = self.limits()
        low = limits.voltage_min_v - VOLTAGE_POLL_MARGIN_V
        high = limits.voltage_max_v + VOLTAGE_POLL_MARGIN_V
        if not (low <= measured <= high):
            self.interlocks.report(FaultCode.VOLTAGE_LIMIT, f"measured amplifier voltage {measured:.2f} V outside "
                                   f"voltage_min_v…voltage_max_v = {limits.voltage_min_v}…"
                                   f"{limits.voltage_max_v} V (±{VOLTAGE_POLL_MARGIN_V} V)", measured)
