"""CanLink: the one object that owns a python-can bus.

- ``can.Bus(**kwargs)`` from configuration; empty kwargs leave the choice to python-can's own
  config file / ``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_BITRATE`` environment variables.
- A reader thread receives every frame and dispatches it to the subscriber of its arbitration id
  (the drivers, interlocks run here).
- Raw frame listeners (``can.Logger``...) get every received frame and every frame sent with
  ``send_logged`` in the order the link saw them, through a queue drained by their own
  ``pzdrig-can-listeners`` thread: neither a sender nor the reader ever waits on a listener.
  A listener that raises is reported as fault ``LISTENER_ERROR`` and removed; a queue that overflows
  (listeners slower than the traffic for ``listener_queue_size`` frames) is ``LISTENER_ERROR`` too.
- Reader death (an exception from ``bus.recv`` or a subscriber) is reported as fault
  ``READER_DEAD``; ``check_reader()`` (the heartbeat's watchdog) also notices a reader thread that
  is gone. The heartbeat itself (content, period, host state) is the driver's:
  ``rig.drivers.heartbeat``.
- Error frames and ``CanError`` on send/receive are reported as fault ``BUS_ERROR``.
"""

from __future__ import annotations

import contextlib
import copy
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import can
import cantools
from pzdrig.rig.link.errors import FaultCallback, LinkError, ignore_fault
from pzdrig.rig.protocol.dbc import load_database

BUS_ERROR = "BUS_ERROR"
READER_DEAD = "READER_DEAD"
LISTENER_ERROR = "LISTENER_ERROR"
LISTENER_POLL_S = 0.005
"""The listener thread looks for queued frames this often, s (frames reach a log <= 5 ms late)."""


class _DropTcpChunkingWarnings(logging.Filter):
    """python-can's socketcand interface warns on every TCP read that ends mid-frame (it then waits
    for the rest, no data is lost); at kHz rates that floods stderr. Other warnings pass."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith("Got incomplete message")


_SOCKETCAND_LOGGER = logging.getLogger("can.interfaces.socketcand.socketcand")
if not any(isinstance(f, _DropTcpChunkingWarnings) for f in _SOCKETCAND_LOGGER.filters):
    _SOCKETCAND_LOGGER.addFilter(_DropTcpChunkingWarnings())

FrameHandler = Callable[[can.Message, float], None]
"""``handler(message, host_time_s)``; ``host_time_s`` is ``time.monotonic()`` at reception."""


class CanLink:
    """A python-can bus with a supervised reader thread, frame listeners and a send lock."""

    def __init__(
        self,
        bus_kwargs: dict[str, Any] | None = None,
        *,
        on_fault: FaultCallback = ignore_fault,
        database: cantools.database.can.Database | None = None,
        recv_timeout_s: float = 0.05,
        listener_queue_size: int = 200_000,
    ) -> None:
        self.bus_kwargs: dict[str, Any] = dict(bus_kwargs or {})
        self.on_fault = on_fault
        self.database = database or load_database()
        self.recv_timeout_s = recv_timeout_s
        self._bus: can.BusABC | None = None
        self._send_lock = threading.Lock()
        self._handlers: dict[int, FrameHandler] = {}
        self._listeners: list[can.Listener] = []
        self.listener_queue_size = listener_queue_size
        self._frame_queue: deque[can.Message] = deque()
        self._dispatch_stop = threading.Event()
        self._delivering = False
        self._frames_dropped = 0
        self._drop_reported = False
        self._dispatcher: threading.Thread | None = None
        self._stopping = threading.Event()
        self._reader: threading.Thread | None = None
        self._reader_death_reported = False
        self.reader_error: BaseException | None = None
        self.frames_received = 0

    # -- lifecycle -------------------------------------------------------------------------------
    def open(self) -> None:
        """Create the bus and start the reader thread (idempotent)."""
        if self._bus is not None:
            return
        try:
            self._bus = can.Bus(**self.bus_kwargs)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise LinkError(f"cannot open CAN bus with {self.bus_kwargs or 'python-can configuration'}: {exc}") from exc
        self._stopping.clear()
        self._reader_death_reported = False
        self.reader_error = None
        self._reader = threading.Thread(target=self._read_loop, name="pzdrig-can-reader", daemon=True)
        self._reader.start()
        if self._dispatcher is None:
            # a fresh queue per open: a listener thread still draining a backlog after close() keeps
            # its own queue and ends at its stop marker, never competing with the new thread
            self._frame_queue = deque()
            self._dispatch_stop = threading.Event()
            self._drop_reported = False
            self._dispatcher = threading.Thread(target=self._dispatch_loop,
                                                args=(self._frame_queue, self._dispatch_stop),
                                                name="pzdrig-can-listeners", daemon=True)
            self._dispatcher.start()

    def close(self) -> None:
        """Stop the reader, shut the bus down, deliver the queued frames (idempotent)."""
        self._stopping.set()
        reader = self._reader
        if reader is not None and reader is not threading.current_thread():
            reader.join(timeout=1.0)
        bus, self._bus = self._bus, None
        if bus is not None:
            with contextlib.suppress(Exception):  # closing must not raise
                bus.shutdown()
        dispatcher, self._dispatcher = self._dispatcher, None
        if dispatcher is not None:
            self._dispatch_stop.set()  # the thread delivers what is queued, then ends
            if dispatcher is not threading.current_thread():  # (not when a listener's fault closed us)
                dispatcher.join(timeout=2.0)

    @property
    def is_open(self) -> bool:
        return self._bus is not None

    @property
    def channel_info(self) -> str:
        return self._bus.channel_info if self._bus is not None else "closed"

    @property
    def reader_alive(self) -> bool:
        return self._reader is not None and self._reader.is_alive()

    def check_reader(self) -> bool:
        """Watchdog: True while the reader thread runs. A reader gone while the link is not closing is
        reported as READER_DEAD (once, also if it ended without an exception); returns False then."""
        if self.reader_alive:
            return True
        if not self._stopping.is_set():
            error = self.reader_error
            self._report_reader_death("CAN reader thread is not running (watchdog)" + (f": {error!r}" if error else ""))
        return False

    @property
    def reader_cpu_time_s(self) -> float:
        """CPU time the frame reader thread has used, s (0.0 before it starts; for benchmarks)."""
        if self._reader is None or self._reader.ident is None:
            return 0.0
        return time.clock_gettime(time.pthread_getcpuclockid(self._reader.ident))

    # -- subscriptions ---------------------------------------------------------------------------
    def subscribe(self, arbitration_id: int, handler: FrameHandler) -> None:
        """Route frames with ``arbitration_id`` to ``handler`` (one per id), called on the reader thread."""
        self._handlers[arbitration_id] = handler

    def add_frame_listener(self, listener: can.Listener) -> None:
        """Give every received and ``send_logged`` frame to a python-can Listener (e.g. ``can.Logger``),
        called on the link's listener thread, in the order the link saw the frames."""
        self._listeners = [*self._listeners, listener]

    def remove_frame_listener(self, listener: can.Listener) -> None:
        self._listeners = [item for item in self._listeners if item is not listener]

    def flush_frame_listeners(self, timeout_s: float = 1.0) -> bool:
        """Wait until the listeners got every frame queued so far; False if ``timeout_s`` ran out."""
        deadline = time.monotonic() + timeout_s
        while self._frame_queue or self._delivering:
            if time.monotonic() > deadline or self._dispatcher is None or not self._dispatcher.is_alive():
                return False
            time.sleep(0.001)
        return True

    @property
    def frames_dropped(self) -> int:
        """Frames not given to the listeners because their queue was full."""
        return self._frames_dropped

    # -- public send/recv over the private transport ---------------------------------------------
    def send(self, message: can.Message, timeout: float | None = 0.1, *, report: bool = True) -> float:
        """Send a frame (not given to the frame listeners); returns ``time.monotonic()`` right after the
        bus accepted it.

        A ``CanError`` is reported as fault BUS_ERROR (unless ``report`` is False: the caller reports)
        and re-raised as LinkError; a closed link is LinkError too (``is_open`` tells them apart).
        """
        try:
            self._send_frame(message, timeout)
        except can.CanError as exc:
            reason = f"sending 0x{message.arbitration_id:03X} failed: {exc}"
            if report:
                self._report(BUS_ERROR, reason, None)
            raise LinkError(reason) from exc
        return time.monotonic()

    def send_signals(self, message_name: str, signals: dict[str, float], timeout: float | None = 0.1) -> float:
        """Encode ``signals`` with the DBC (cantools, strict range checks) and send; see ``send``."""
        return self.send_logged(self.encode(message_name, signals), timeout)

    def encode(self, message_name: str, signals: dict[str, float]) -> can.Message:
        """A frame for ``message_name`` encoded by cantools from the DBC (strict range checks)."""
        message = self.database.get_message_by_name(message_name)
        data = message.encode(signals, strict=True)
        return can.Message(arbitration_id=message.frame_id, data=data, is_extended_id=False)

    def send_logged(self, frame: can.Message, timeout: float | None = 0.1) -> float:
        """``send`` and then give the frame to the frame listeners; returns the send time."""
        sent = self.send(frame, timeout)
        if self._listeners:  # log our own traffic too, as a bus analyser would see it: each send at its time
            logged = copy.copy(frame)  # pre-built frames are sent again: never reuse an earlier send's stamp
            logged.timestamp = time.time()  # python-can's receive timestamps are time.time() too
            self._enqueue_frame(logged)
        return sent

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """Receive one frame (used by the reader thread; do not call while it runs)."""
        return self._recv_frame(timeout)

    def _send_frame(self, message: can.Message, timeout: float | None) -> None:
        bus = self._bus
        if bus is None:
            raise LinkError("CAN link is not open")
        with self._send_lock:
            bus.send(message, timeout=timeout)

    def _recv_frame(self, timeout: float | None) -> can.Message | None:
        bus = self._bus
        if bus is None:
            raise LinkError("CAN link is not open")
        return bus.recv(timeout=timeout)

    # -- threads ---------------------------------------------------------------------------------
    def _read_loop(self) -> None:
        handlers = self._handlers
        recv = self.recv
        timeout = self.recv_timeout_s
        try:
            while not self._stopping.is_set():
                message = recv(timeout)
                if message is None:
                    continue
                host_time_s = time.monotonic()
                self.frames_received += 1
                if message.is_error_frame:
                    self._report(BUS_ERROR, f"error frame on the bus: id 0x{message.arbitration_id:X}, "
                                 f"data {bytes(message.data).hex() or '-'} (limit: no error frames)", None)
                else:
                    handler = handlers.get(message.arbitration_id)
                    if handler is not None:
                        handler(message, host_time_s)
                if self._listeners:
                    self._enqueue_frame(message)
        except BaseException as exc:  # noqa: BLE001 - any death is reported, never silent
            if self._stopping.is_set() and self._bus is None:
                return  # shut down under our feet during close()
            self.reader_error = exc
            code = BUS_ERROR if isinstance(exc, can.CanError) else READER_DEAD
            self._report_reader_death(f"CAN reader thread died: {type(exc).__name__}: {exc}", code)

    def _enqueue_frame(self, message: can.Message) -> None:
        """Hand a frame to the listener thread: one ``deque.append`` (atomic, no lock, no wake-up)."""
        frames = self._frame_queue
        if len(frames) < self.listener_queue_size:
            frames.append(message)
            return
        self._frames_dropped += 1
        if not self._drop_reported:
            self._drop_reported = True
            self._report(LISTENER_ERROR, f"frame listeners fell behind: {len(frames)} frames queued "
                         f"(limit listener_queue_size = {self.listener_queue_size}), frames are being dropped", None)

    def _dispatch_loop(self, frames: deque[can.Message], stop: threading.Event) -> None:
        """Deliver queued frames in order, polling every LISTENER_POLL_S (batches: few GIL hand-overs)."""
        while True:
            stopping = stop.is_set()
            if frames:
                self._delivering = True
                try:
                    while frames:
                        self._deliver(frames.popleft())
                finally:
                    self._delivering = False
            elif stopping:
                return
            else:
                stop.wait(LISTENER_POLL_S)

    def _deliver(self, message: can.Message) -> None:
        for listener in self._listeners:
            try:
                listener.on_message_received(message)
            except Exception as exc:  # noqa: BLE001 - recorded, never silent; the others go on
                self.remove_frame_listener(listener)
                self._report(LISTENER_ERROR, f"frame listener {listener!r} raised "
                             f"{type(exc).__name__}: {exc} (removed)", None)

    def _report_reader_death(self, reason: str, code: str = READER_DEAD) -> None:
        if self._reader_death_reported:
            return
        self._reader_death_reported = True
        if code != READER_DEAD:
            self._report(code, reason, None)
        self._report(READER_DEAD, reason, None)

    def _report(self, code: str, reason: str, value: float | None) -> None:
        with contextlib.suppress(Exception):  # the callback must not kill the caller
            self.on_fault(code, reason, value)
