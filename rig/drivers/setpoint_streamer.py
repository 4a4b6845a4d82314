"""SetpointStreamer: keeps the rig's setpoint buffer filled from a displacement array (thread of its own).

Sequence: SETPOINT_CONFIG with reset -> wait for SETPOINT_STATUS IDLE (its ``buffer_free`` is the
capacity) -> SETPOINT_STREAM frames (3 points each, the last one with ``setpoint_end``) into the free
space, at most ``max_frames_per_wake`` per status while prefilling -> WAVEFORM_CMD STREAM once
``start_points`` are sent (half the buffer, or all) -> on every SETPOINT_STATUS (20 ms) more frames
into the space freed (no per-status limit then: the freed space is what the rig consumed, and after
a late status the catch-up must go out at once).
Flow control from the status alone (rig/protocol/README.md): the rig holds
``capacity - buffer_free + max(points_played - 1, 0)`` points of this stream, so points in flight =
sent - that, and the free space left = ``buffer_free`` - in flight; a late status only makes the
estimate conservative. The thread ends after the end frame.

The reader thread only stores the status and sets an event (``on_status``): it never waits on the
streamer. The streamer's death (any exception, a failed send, no SETPOINT_STATUS for
``status_timeout_s``) calls ``on_dead(reason)`` once (the ``Rig`` records SETPOINT_STREAM_DEAD and
goes to its safe state). ``stop()`` ends the thread without an end frame (the rig times out unless
the owner sends HOLD).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable

import numpy as np
from pzdrig.rig.drivers.actuator import POINTS_PER_FRAME, HydraulicActuator, SetpointStatusFrame
from pzdrig.rig.protocol.enums import SetpointState

MAX_FRAMES_PER_WAKE = 120
"""SETPOINT_STREAM frames sent per SETPOINT_STATUS at most while prefilling (a burst of 120 frames is
≈ 16 ms of a 1 Mbit/s bus, where 0x113 outranks SAMPLE); the buffer's first half fills in ~6 statuses."""


class SetpointStreamer:
    """Streams ``points_m`` (m, one per ``point_period_s``) to the rig; see the module docstring."""

    def __init__(self, actuator: HydraulicActuator, points_m: np.ndarray, point_period_s: float,
                 stream_timeout_s: float, on_dead: Callable[[str], None], *,
                 max_frames_per_wake: int = MAX_FRAMES_PER_WAKE, status_timeout_s: float = 0.5) -> None:
        self.actuator = actuator
        self.points_m = np.asarray(points_m, dtype=float)
        self.point_period_s = float(point_period_s)
        self.stream_timeout_s = float(stream_timeout_s)
        self.on_dead = on_dead
        self.max_frames_per_wake = max_frames_per_wake
        self.capacity = 0  # the rig's buffer, points (from the IDLE status after the reset)
        self.start_points = 0
        self.status_timeout_s = status_timeout_s
        self.frames_total = -(-len(self.points_m) // POINTS_PER_FRAME)
        self.frames_sent = 0
        self.started = False  # WAVEFORM_CMD STREAM sent
        self.finished = False  # end frame sent
        self.reset_confirmed = False  # a SETPOINT_STATUS IDLE came after the reset
        self.death_reason = ""
        self._status: SetpointStatusFrame | None = None
        self._status_event = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._dead_reported = False

    @property
    def points_total(self) -> int:
        return len(self.points_m)

    @property
    def points_sent(self) -> int:
        return min(self.frames_sent * POINTS_PER_FRAME, len(self.points_m))

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def thread(self) -> threading.Thread | None:
        return self._thread

    def start(self) -> None:
        thread = threading.Thread(target=self._run, name="pzdrig-setpoint-streamer", daemon=True)
        thread.start()
        self._thread = thread  # only once alive: the watchdog never sees a thread not yet started

    def stop(self, timeout_s: float = 1.0) -> None:
        """End the thread (no end frame, nothing else sent), waiting up to ``timeout_s`` for it (0: not at
        all); idempotent, callable from any thread."""
        self._stop.set()
        self._status_event.set()
        thread = self._thread
        if timeout_s > 0 and thread is not None and thread is not threading.current_thread():
            thread.join(timeout_s)

    def on_status(self, status: SetpointStatusFrame) -> None:
        """SETPOINT_STATUS from the reader thread: store it and wake the streamer (never blocks)."""
        self._status = status
        self._status_event.set()

    def check(self) -> None:
        """Watchdog (supervisor thread): a thread that is gone before the end frame is a death."""
        if self._thread is not None and not self._thread.is_alive() and not self.finished and not self._stop.is_set():
            self._dead(f"setpoint streamer thread is not running after {self.frames_sent} of "
                       f"{self.frames_total} frames (watchdog)")

    # -- thread ----------------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._stream()
        except BaseException as exc:  # noqa: BLE001 - any death is reported, never silent
            if not self._stop.is_set():
                self._dead(f"setpoint streamer died after {self.frames_sent} of {self.frames_total} frames: "
                           f"{type(exc).__name__}: {exc}")

    def _stream(self) -> None:
        reset_at = self.actuator.configure_setpoints(self.point_period_s, self.stream_timeout_s, reset=True)
        status = self._wait_status(lambda s: s.host_time_s > reset_at and s.state == SetpointState.IDLE.name,
                                   "IDLE after the reset")
        if status is None:
            return
        self.reset_confirmed = True
        self.capacity = status.buffer_free
        self.start_points = min(len(self.points_m), max(self.capacity // 2, 2))
        self._send_budget(status)
        while not self._stop.is_set() and not self.finished:
            status = self._wait_status(lambda s: True, "while streaming")
            if status is None:
                return
            if status.state in (SetpointState.DONE.name, SetpointState.FAULT.name):
                return  # stopped or failed on the rig (its FAULT frame says why); nothing more to send
            self._send_budget(status)

    def _wait_status(self, accept: Callable[[SetpointStatusFrame], bool], what: str) -> SetpointStatusFrame | None:
        """The next SETPOINT_STATUS ``accept`` takes; None if stopped; death after ``status_timeout_s``."""
        deadline = time.monotonic() + self.status_timeout_s
        while not self._stop.is_set():
            self._status_event.clear()
            status = self._status
            if status is not None and accept(status):
                self._status = None
                return status
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no SETPOINT_STATUS {what} for {self.status_timeout_s:.3f} s "
                                   f"(limit status_timeout_s = {self.status_timeout_s:.3f} s)")
            self._status_event.wait(left)
        return None

    def _rig_holds(self, status: SetpointStatusFrame) -> int:
        """Points of this stream the rig had received at ``status``: written = capacity - free + released."""
        if status.state == SetpointState.IDLE.name:
            return 0
        return self.capacity - status.buffer_free + max(status.points_played - 1, 0)

    def _send_budget(self, status: SetpointStatusFrame) -> None:
        free_points = status.buffer_free - (self.points_sent - self._rig_holds(status))
        points = self.points_m
        frames = 0
        limit = self.max_frames_per_wake if not self.started else self.frames_total
        while frames < limit and self.frames_sent < self.frames_total and not self._stop.is_set():
            first = self.frames_sent * POINTS_PER_FRAME
            chunk = points[first:first + POINTS_PER_FRAME]
            if len(chunk) > free_points:
                break
            end = self.frames_sent == self.frames_total - 1
            self.actuator.send_setpoints(self.frames_sent % 256, chunk.tolist(), end=end)
            self.frames_sent += 1
            frames += 1
            free_points -= len(chunk)
            if end:
                self.finished = True
        if not self.started and self.points_sent >= self.start_points and not self._stop.is_set():
            self.actuator.start_stream()  # after the frames, on the same link: the rig has them first
            self.started = True

    def _dead(self, reason: str) -> None:
        if self._dead_reported:
            return
        self._dead_reported = True
        self.death_reason = reason
        with contextlib.suppress(Exception):  # the callback must not kill the caller
            self.on_dead(reason)
