"""The host heartbeat: HEARTBEAT every ``period_s`` while the host is alive (the rig trips after 0.1 s).

Two senders with one interface (``start``, ``stop``, ``feed``, ``alive``, ``max_interval_s``,
``death_reason``):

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
- ``ThreadHeartbeat``: the ``CanLink``'s own heartbeat thread (in-process buses such as ``virtual``).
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

from rig.link.can_link import CanLink
from rig.link.errors import FaultCallback, LinkError, ignore_fault

HEARTBEAT_DEAD = "HEARTBEAT_DEAD"
PROCESS_INTERFACES = frozenset({"socketcan", "socketcand", "kvaser"})
"""python-can interfaces on which a second process can open the same channel."""


def wants_process(interface: str | None, setting: bool | None) -> bool:
    """``setting`` if given, else True for an interface in ``PROCESS_INTERFACES``."""
    return setting if setting is not None else interface in PROCESS_INTERFACES


class ThreadHeartbeat:
    """The heartbeat thread inside ``CanLink`` (same GIL as the host); ``feed`` is not needed."""

    mode = "thread"
    scheduling = "a thread of the host process"

    def __init__(self, link: CanLink) -> None:
        self._link = link

    def start(self) -> None:
        self._link.start_heartbeat()

    def stop(self) -> None:
        """Nothing to do: ``CanLink.close()`` stops the thread."""

    def feed(self, host_state: int) -> None:
        """The thread reads ``CanLink.host_state`` itself."""

    @property
    def alive(self) -> bool:
        return self._link.heartbeat_alive

    @property
    def max_interval_s(self) -> float:
        return self._link.heartbeat_max_interval_s

    @property
    def pid(self) -> int | None:
        return None

    def death_reason(self) -> str:
        return "heartbeat thread is not running (supervisor)"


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
        process = subprocess.Popen([sys.executable, "-m", "rig.drivers.heartbeat_child"], stdin=subprocess.PIPE,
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
