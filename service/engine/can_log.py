"""Raw CAN traffic of a run into its CAN log (BLF/ASC, ``storage.can_log_file``), off the rig's threads.

Every ``commit_period_s`` (the run's flush period) the ``can-log`` thread calls the log's ``flush()``
(frames so far written and fsync'd). A failed write or a dead writer is never silent: the error goes
to the run's ``on_error`` (the run fails with its reason) and the tap stops logging that run.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable

import can

log = logging.getLogger(__name__)


class FrameTap(can.Listener):
    """Attached once to the rig; hands raw frames to the current run's CAN logger on its own thread.

    ``on_message_received`` runs on the link's frame-listener thread (which the heartbeat and the
    reader never wait on) and only appends to a deque: compression and file I/O of the BLF/ASC
    writer happen on the ``can-log`` thread, so a slow disk cannot back up the link's queue either.
    """

    def __init__(self, drain_period_s: float = 0.05, commit_period_s: float = 0.5) -> None:
        self._frames: deque[can.Message] = deque()
        self._target: can.Listener | None = None
        self._on_error: Callable[[BaseException], None] | None = None
        self._commit_period_s = commit_period_s
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._drain_period_s = drain_period_s
        self._thread = threading.Thread(target=self._run, name="can-log", daemon=True)
        self._thread.start()

    def on_message_received(self, msg: can.Message) -> None:
        if self._target is not None:
            self._frames.append(msg)

    def attach(self, target: can.Listener, on_error: Callable[[BaseException], None] | None = None) -> None:
        """Log to ``target`` from now on; a write error of ``target`` goes to ``on_error``."""
        with self._lock:
            self._frames.clear()
            self._target = target
            self._on_error = on_error

    def detach(self) -> can.Listener | None:
        """Stop collecting, write what is queued, return the logger (the caller stops it)."""
        with self._lock:
            target, self._target = self._target, None
            self._on_error = None
            self._drain(target)
        return target

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=5.0)

    def _drain(self, target: can.Listener | None) -> None:
        frames = self._frames
        while frames:
            msg = frames.popleft()
            if target is not None:
                target.on_message_received(msg)

    def _run(self) -> None:
        next_commit = time.monotonic() + self._commit_period_s
        while not self._stop.is_set():
            self._wake.wait(self._drain_period_s)
            with self._lock:
                target, on_error = self._target, self._on_error
                try:
                    self._drain(target)
                    if target is not None and time.monotonic() >= next_commit:
                        next_commit = time.monotonic() + self._commit_period_s
                        flush = getattr(target, "flush", None)
                        if flush is not None:
                            flush()
                except Exception as exc:  # noqa: BLE001 - reported to the run, never silent
                    log.error("CAN log writer failed; frames of this run are no longer logged: %s", exc)
                    self._target = self._on_error = None
                    self._frames.clear()
                    if on_error is not None:
                        try:
                            on_error(exc)
                        except Exception:  # noqa: BLE001 - keep the tap alive for the next run
                            log.exception("reporting the CAN log failure")
