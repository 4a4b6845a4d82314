"""The host heartbeat: HEARTBEAT every ``period_s`` while the host is alive (the rig trips after 0.1 s).

Two senders with one interface (``start``, ``stop``, ``host_state``, ``feed``, ``alive``,
``max_interval_s``, ``death_reason``). The frame: an 8-bit counter and the host state (``HOST_IDLE``,
``HOST_RUNNING``, ``HOST_FAULT``, the DBC's host_state table), which the ``Rig`` sets in ``host_state``.

- ``HeartbeatProcess``: a child process (``rig.drivers.heartbeat_child``) with a CAN bus handle of
  its own. It shares no GIL with the host, so a busy or descheduled host thread cannot stretch the
  heartbeat (measured in a 5 kHz capture under the web server: 50-108 ms in a thread, see
  ``rig/README.md``). The host's supervisor feeds it the host state every 5 ms; with no feed for
  ``host_timeout_s`` (host stalled, supervisor dead) or the host process gone (pipe EOF), it stops
  beating, so the rig's watchdog still trips. A child that dies or stops by itself is fault
  ``HEARTBEAT_DEAD`` with its reason. Needs an interface that allows a second handle on the channel
  (socketcan, socketcand, kvaser: ``PROCESS_INTERFACES``). It asks for real-time scheduling
  (``rt_priority``, see ``heartbeat_child``): under CPU load a normally scheduled process waits
  for a CPU for longer than the watchdog allows.
- ``ThreadHeartbeat``: a heartbeat thread in the host process (in-process buses such as ``virtual``),
  sending through ``CanLink.send``. Each beat it asks ``CanLink.check_reader()`` first: with the
  reader gone (reported as READER_DEAD) it stops beating, so the rig firmware stops the actuator by
  itself; it also ends, quietly, when the link is closed. A failed send is BUS_ERROR (once per run
  of failures); an exception that ends the thread is HEARTBEAT_DEAD.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

import can
from pzdrig.rig.config import RigConfig
from pzdrig.rig.link.can_link import BUS_ERROR, CanLink
from pzdrig.rig.link.errors import FaultCallback, LinkError, ignore_fault
from pzdrig.rig.protocol.enums import HostState

HEARTBEAT_DEAD = "HEARTBEAT_DEAD"
HOST_IDLE, HOST_RUNNING, HOST_FAULT = int(HostState.IDLE), int(HostState.RUNNING), int(HostState.FAULT)
PROCESS_INTERFACES = frozenset({"socketcan", "socketcand", "kvaser"})
"""python-can interfaces on which a second process can open the same channel."""


def wants_process(interface: str | None, setting: bool | None) -> bool:
    """``setting`` if given, else True for an interface in ``PROCESS_INTERFACES``."""
    return setting if setting is not None else interface in PROCESS_INTERFACES


def heartbeat_for(config: RigConfig, link: CanLink, on_fault: FaultCallback = ignore_fault) -> Heartbeat:
    """The heartbeat ``config`` asks for: a ``HeartbeatProcess`` if ``wants_process``, else a
    ``ThreadHeartbeat`` on ``link``; both report to ``on_fault``."""
    if wants_process(config.can.interface, config.heartbeat_process):
        return HeartbeatProcess(config.can.bus_kwargs(), config.heartbeat_period_s, config.heartbeat_host_timeout_s,
                                on_fault=on_fault, rt_priority=config.heartbeat_rt_priority)
    return ThreadHeartbeat(link, config.heartbeat_period_s, on_fault=on_fault)


class ThreadHeartbeat:
    """HEARTBEAT from a thread of the host process (same GIL as the host); see the module docstring."""

    mode = "thread"
    scheduling = "a thread of the host process"

    def __init__(self, link: CanLink, period_s: float = 0.02, on_fault: FaultCallback = ignore_fault) -> None:
        self.period_s = period_s
        self.on_fault = on_fault
        self.host_state = HOST_IDLE
        """Host state in the next beat (``HOST_IDLE``/``HOST_RUNNING``/``HOST_FAULT``)."""
        self.max_interval_s = 0.0
        """Longest time between two heartbeat sends so far, s (diagnostics: the rig trips at 0.1 s)."""
        self._link = link
        self._counter = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def start(self) -> None:
        """Start the thread (idempotent); LinkError if the link is not open."""
        if not self._link.is_open:
            raise LinkError("CAN link is not open")
        if self.alive:
            return
        self._stop = threading.Event()  # one per thread: a thread still ending keeps its own
        self._thread = threading.Thread(target=self._beat, args=(self._stop,), name="pzdrig-can-heartbeat",
                                        daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and wait up to 1 s for it (idempotent)."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=1.0)

    def feed(self, host_state: int) -> None:
        """Set ``host_state`` (a thread in the host process needs no "host alive" feed)."""
        self.host_state = host_state

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def pid(self) -> int | None:
        return None

    def death_reason(self) -> str:
        return "heartbeat thread is not running (supervisor)"

    def _beat(self, stop: threading.Event) -> None:
        link, period = self._link, self.period_s
        message = link.database.get_message_by_name("HEARTBEAT")
        next_time = time.monotonic()
        last_sent: float | None = None
        send_failed = False
        try:
            while not stop.is_set():
                if not link.check_reader():
                    return  # no heartbeat without feedback (or the link closed): the rig stops by itself
                data = message.encode({"heartbeat_counter": self._counter, "host_state": self.host_state})
                try:
                    sent = link.send(can.Message(arbitration_id=message.frame_id, data=data, is_extended_id=False),
                                     timeout=period, report=False)
                    if last_sent is not None and sent - last_sent > self.max_interval_s:
                        self.max_interval_s = sent - last_sent
                    last_sent = sent
                    send_failed = False
                except LinkError as exc:
                    if not link.is_open:
                        return  # closed under us: an orderly end, as ``CanLink.close()`` intends
                    if not send_failed:
                        self._report(BUS_ERROR, f"heartbeat send failed: {exc.__cause__ or exc}")
                    send_failed = True
                self._counter = (self._counter + 1) & 0xFF
                next_time += period
                delay = next_time - time.monotonic()
                if delay < -period:  # far behind (process starved): resynchronise
                    next_time = time.monotonic()
                    delay = 0.0
                stop.wait(max(delay, 0.0))
        except BaseException as exc:  # noqa: BLE001 - any death is reported, never silent
            if not stop.is_set():
                self._report(HEARTBEAT_DEAD, f"heartbeat thread died: {type(exc).__name__}: {exc}")

    def _report(self, code: str, reason: str) -> None:
        with contextlib.suppress(Exception):  # the callback must not kill the heartbeat
            self.on_fault(code, reason, None)


class HeartbeatProcess:
    """HEARTBEAT from a child process, fed by the host; see the module docstring."""

    mode = "process"

    def __init__(self, bus_kwargs: dict, period_s: float = 0.02, host_timeout_s: float = 0.25,
                 on_fault: FaultCallback = ignore_fault, rt_priority: int = 0) -> None:
        self.bus_kwargs = dict(bus_kwargs)
        self.period_s = period_s
        self.host_timeout_s = host_timeout_s
        self.rt_priority = rt_priority
        self.scheduling = "not started"
        """The child's scheduling policy as it reported it, e.g. ``SCHED_FIFO 10``."""
        self.on_fault = on_fault
        self.host_state = HOST_IDLE
        """Host state the ``Rig`` supervisor feeds to the child (``HOST_IDLE``/``HOST_RUNNING``/``HOST_FAULT``)."""
        self.max_interval_s = 0.0
        """Longest time between two heartbeat sends of the current child, s (reported by it)."""
        self._process: subprocess.Popen | None = None
        self._monitor: threading.Thread | None = None
        self._stopping = False
        self._last_words = ""
        self._stderr = None

    # -- lifecycle -------------------------------------------------------------------------------
    def start(self, ready_timeout_s: float = 20.0) -> None:
        """Start the child and wait until it sent its first heartbeat (LinkError if it does not)."""
        if self.alive:
            return
        self.stop()
        self._stopping, self._last_words, self.max_interval_s = False, "", 0.0
        self._stderr = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 - closed in stop()
        process = subprocess.Popen([sys.executable, "-m", "pzdrig.rig.drivers.heartbeat_child"], stdin=subprocess.PIPE,
                                   stdout=subprocess.PIPE, stderr=self._stderr, bufsize=0)
        self._process = process
        config = {"bus_kwargs": self.bus_kwargs, "period_s": self.period_s, "host_timeout_s": self.host_timeout_s,
                  "rt_priority": self.rt_priority}
        process.stdin.write((json.dumps(config) + "\n").encode())
        ready = threading.Event()
        self._monitor = threading.Thread(target=self._watch, args=(process, ready), name="pzdrig-heartbeat-monitor",
                                         daemon=True)
        self._monitor.start()
        deadline = time.monotonic() + ready_timeout_s
        while not ready.wait(0.01):
            self.feed(0)  # keep it fed while it starts (it times out from its own start)
            if process.poll() is not None or time.monotonic() > deadline:
                reason = self.death_reason()
                self.stop()
                raise LinkError(f"heartbeat process did not start within {ready_timeout_s} s: {reason}")
        os.set_blocking(process.stdin.fileno(), False)

    def stop(self) -> None:
        """Close the feed pipe (the child stops beating at once), wait up to 1 s, then kill it."""
        self._stopping = True
        process, self._process = self._process, None
        if process is not None:
            with contextlib.suppress(OSError):
                process.stdin.close()
            try:
                process.wait(1.0)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        monitor, self._monitor = self._monitor, None
        if monitor is not None and monitor is not threading.current_thread():
            monitor.join(timeout=1.0)
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None

    def feed(self, host_state: int) -> None:
        """Tell the child the host is alive and in ``host_state`` (never blocks, never raises)."""
        process = self._process
        if process is None:
            return
        with contextlib.suppress(BlockingIOError, OSError, ValueError):  # a child that does not read is stalled or dead: the monitor reports it
            os.write(process.stdin.fileno(), bytes((host_state & 0xFF,)))

    # -- state -----------------------------------------------------------------------------------
    @property
    def alive(self) -> bool:
        process = self._process
        return process is not None and process.poll() is None

    @property
    def pid(self) -> int | None:
        process = self._process
        return None if process is None else process.pid

    def death_reason(self) -> str:
        """Why the child is not running: its exit status and its own last words (or stderr)."""
        process = self._process
        if process is None:
            return "heartbeat process not started"
        code = process.poll()
        if code is None:
            return f"heartbeat process {process.pid} is running"
        status = f"signal {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"
        words = self._last_words or self._stderr_tail()
        return f"heartbeat process {process.pid} ended ({status})" + (f": {words}" if words else "")

    # -- internals -------------------------------------------------------------------------------
    def _watch(self, process: subprocess.Popen, ready: threading.Event) -> None:
        """Read the child's report lines; at EOF report HEARTBEAT_DEAD unless we are stopping it."""
        try:
            for line in process.stdout:
                report = json.loads(line)
                if report.get("ready"):
                    ready.set()
                elif "scheduling" in report:
                    self.scheduling = str(report["scheduling"])
                elif "max_interval_s" in report:
                    self.max_interval_s = float(report["max_interval_s"])
                elif "fault" in report:
                    self.on_fault(str(report["fault"]), str(report.get("reason", "")), None)
                elif "exit" in report:
                    self._last_words = str(report["exit"])
        except Exception as exc:  # noqa: BLE001 - a garbled report is a dead heartbeat too
            self._last_words = f"unreadable report from the heartbeat process: {type(exc).__name__}: {exc}"
            process.kill()
        process.wait()
        if not self._stopping and process is self._process:
            self.on_fault(HEARTBEAT_DEAD, self.death_reason(), None)

    def _stderr_tail(self) -> str:
        handle = self._stderr
        if handle is None or handle.closed:
            return ""
        handle.seek(0)
        return handle.read()[-500:].strip()


Heartbeat = HeartbeatProcess | ThreadHeartbeat
"""Either heartbeat (same interface)."""
