"""Supervisor: the ``Rig``'s 5 ms thread for interlock timeouts and the heartbeat's feed and liveness."""

from __future__ import annotations

import threading
from collections.abc import Callable

from pzdrig.rig.drivers.heartbeat import Heartbeat
from pzdrig.rig.interlocks import Interlocks
from pzdrig.rig.link.can_link import CanLink
from pzdrig.rig.records import FaultCode

SUPERVISOR_PERIOD_S = 0.005
"""The supervisor runs this often, s."""


class Supervisor:
    """Thread ``pzdrig-rig-supervisor``: every ``SUPERVISOR_PERIOD_S`` until ``closing`` is set,
    ``Interlocks.check_timeouts()``; while the CAN reader is alive (no feed without one: a heartbeat
    process then stops beating) it feeds the heartbeat its ``host_state`` and reports a heartbeat
    that stopped as HEARTBEAT_DEAD with its reason (not while ``relinking`` or closing), and runs the
    ``watchdogs`` (e.g. the setpoint streamer's liveness). An exception of its own is recorded as
    READER_DEAD, never silent."""

    def __init__(self, interlocks: Interlocks, link: CanLink, heartbeat: Heartbeat,
                 closing: threading.Event) -> None:
        self.interlocks = interlocks
        self.link = link
        self.heartbeat = heartbeat
        self.closing = closing
        self.relinking = False
        """True while the owner restarts link and heartbeat: a stopped heartbeat is expected then."""
        self._thread: threading.Thread | None = None
        self.watchdogs: list[Callable[[], None]] = []
        """Called every period on this thread (replace the list, do not mutate it)."""

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="pzdrig-rig-supervisor", daemon=True)
        self._thread.start()

    def join(self, timeout_s: float = 2.0) -> None:
        """Wait for the thread to end (after ``closing`` was set)."""
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=timeout_s)

    def relink(self) -> None:
        """Restart a dead reader or heartbeat: heartbeat stop, link close + open, heartbeat start; the
        heartbeat stopped meanwhile is not reported. LinkError if the link or heartbeat cannot start."""
        self.relinking = True
        try:
            self.heartbeat.stop()
            self.link.close()
            self.link.open()
            self.heartbeat.start()
        finally:
            self.relinking = False

    def _run(self) -> None:
        interlocks, link, heartbeat, closing = self.interlocks, self.link, self.heartbeat, self.closing
        while not closing.wait(SUPERVISOR_PERIOD_S):
            try:
                interlocks.check_timeouts()
                for watchdog in self.watchdogs:
                    watchdog()
                if link.reader_alive:
                    heartbeat.feed(heartbeat.host_state)
                    if not heartbeat.alive and not (self.relinking or closing.is_set()):
                        interlocks.report(FaultCode.HEARTBEAT_DEAD, heartbeat.death_reason())
            except Exception as exc:  # noqa: BLE001 - never silent
                interlocks.report(FaultCode.READER_DEAD, f"rig supervisor error: {type(exc).__name__}: {exc}")
