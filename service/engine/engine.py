"""The run engine: one run at a time on one rig, a FIFO queue, and every exit path safe.

A worker thread takes the queue's runs and hands each to the ``Executor`` (``executor.py``: arm,
step procedures, finish, rig safe), whose steps are ``procedures.py``/``streamed_steps.py`` classes and whose records are
kept by a ``Recorder`` (``recorder.py``). Request threads only set a run's flags (pause, hold,
resume, abort: each checked against ``states.REQUESTS``) and wake the worker, except ``estop``,
which calls ``RigPort.estop`` directly, bypassing the queue. The rig and the clock are injected
(``ports.py``): ``Rig`` and ``RealClock`` in the service, fakes in the step-logic tests, which call
``attach`` and ``run_next`` on their own thread instead of ``start``.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Callable, Mapping
from pathlib import Path

from pzdrig.rig.records import Fault
from pzdrig.service.engine.can_log import FrameTap
from pzdrig.service.engine.capture import SampleFeed
from pzdrig.service.engine.executor import EngineOptions, Executor
from pzdrig.service.engine.live import LiveHub
from pzdrig.service.engine.ports import Clock, RealClock, RigPort
from pzdrig.service.engine.run import ActiveRun
from pzdrig.service.engine.states import InvalidTransition, RunRequest, RunState
from pzdrig.service.sequence_limits import LINK_SAMPLE_RATE_MAX_HZ
from pzdrig.service.sequences import Sequence
from pzdrig.service.storage.db import Database
from pzdrig.service.storage.run_store import mark_interrupted, run_dir

log = logging.getLogger(__name__)

NONFATAL_FAULT_CODES: frozenset[str] = frozenset({"MONITOR_GAP"})
"""Faults recorded with the run that do not fail it: one missing SAMPLE_MONITOR frame (that sample's
monitor columns are NaN; ten in a row trip MONITOR_LOST, which fails it). The rig trips on every other."""
POLL_PERIOD_S = 0.2


class RunEngine:
    """Queue + worker over one rig; see the module docstring."""

    def __init__(self, rig: RigPort, db: Database, runs_dir: Path, hub: LiveHub,
                 metadata: Callable[[], Mapping[str, object]], flush_period_s: float = 0.5,
                 can_log_format: str = "blf", live_rate_hz: float = 20.0, voltage_settle_timeout_s: float = 5.0,
                 clock: Clock | None = None, link_sample_rate_hz: float = LINK_SAMPLE_RATE_MAX_HZ) -> None:
        self.rig = rig
        self.db = db
        self.runs_dir = runs_dir
        self.hub = hub
        self.clock: Clock = clock if clock is not None else RealClock()
        self.options = EngineOptions(flush_period_s, can_log_format, live_rate_hz, voltage_settle_timeout_s,
                                     link_sample_rate_hz)
        self._queue: deque[ActiveRun] = deque()
        self._runs: dict[str, ActiveRun] = {}
        self._cv = threading.Condition()
        self._active: ActiveRun | None = None
        self._stopping = False
        self._stop_polling = threading.Event()
        self.estop_latched = False
        self.estop_reason = ""
        self.frame_tap = FrameTap(commit_period_s=flush_period_s)
        self.feed = SampleFeed()
        self.executor = Executor(rig, db, hub, runs_dir, self.frame_tap, self.feed, self.clock, metadata,
                                 self.options)
        self._worker = threading.Thread(target=self._work, name="run-engine", daemon=True)
        self._poller = threading.Thread(target=self._poll, name="run-poller", daemon=True)

    # lifecycle ----------------------------------------------------------------------------------
    def start(self) -> list[str]:
        """``attach``, then start the worker and the poller; the ids of the runs marked interrupted."""
        interrupted = self.attach()
        self._worker.start()
        self._poller.start()
        return interrupted

    def attach(self) -> list[str]:
        """Mark crashed runs interrupted and attach the rig listeners (no thread started)."""
        interrupted = self.recover()
        self.rig.add_sample_listener(self.feed.on_sample)
        self.rig.add_fault_listener(self._on_fault)
        self.rig.add_frame_listener(self.frame_tap)
        return interrupted

    def recover(self) -> list[str]:
        now = self.clock.time()
        ids = self.db.mark_active_runs_interrupted()
        ids += self.db.mark_queued_runs_interrupted("service restarted before the run started", now)
        for run_id in ids:
            mark_interrupted(run_dir(self.runs_dir, run_id), "service stopped during the run", now)
        return ids

    def shutdown(self, reason: str = "service shutdown") -> None:
        with self._cv:
            self._stopping = True
            for run in list(self._queue):
                self.executor.recorder(run).set_state(RunState.ABORTED, reason)
            self._queue.clear()
            active = self._active
            if active is not None:
                active.abort_reason = reason
                active.signal()
            self._cv.notify_all()
        self._stop_polling.set()
        if self._worker.is_alive():
            self._worker.join(timeout=15.0)
        if self._poller.is_alive():
            self._poller.join(timeout=2.0)
        self.frame_tap.close()

    # requests -----------------------------------------------------------------------------------
    def submit(self, run_id: str, sequence: Sequence, operator: str | None) -> ActiveRun:
        run = ActiveRun(run_id, sequence, operator)
        self.db.insert_run(run_id, sequence.model_dump(mode="json"), operator, len(sequence.steps))
        with self._cv:
            self._runs[run_id] = run
            self._queue.append(run)
            self._cv.notify_all()
        self.hub.publish("state", {"run_id": run_id, "state": RunState.QUEUED.value, "reason": ""})
        return run

    @property
    def active_run_id(self) -> str | None:
        active = self._active
        return active.run_id if active is not None else None

    @property
    def last_sample_host_s(self) -> float | None:
        """Host monotonic time of the rig's latest sample, s (None before any)."""
        return self.feed.last_sample_host_s

    def queued_run_ids(self) -> list[str]:
        with self._cv:
            return [run.run_id for run in self._queue]

    def get(self, run_id: str) -> ActiveRun | None:
        return self._runs.get(run_id)

    def queue_position(self, run_id: str) -> int | None:
        with self._cv:
            for position, run in enumerate(self._queue):
                if run.run_id == run_id:
                    return position
        return None

    def pause(self, run_id: str) -> RunState:
        """Pause at the end of the current step."""
        run = self._require_live(run_id)
        run.machine.accept(RunRequest.PAUSE)
        run.pause_requested = True
        return run.machine.state

    def hold(self, run_id: str) -> RunState:
        """Stop the actuator now; the step is repeated on resume."""
        run = self._require_live(run_id)
        run.machine.accept(RunRequest.HOLD)
        if run.machine.state is RunState.RUNNING:
            run.hold_requested = True
            self.rig.hold()
            run.wake.set()
        return run.machine.state

    def resume(self, run_id: str) -> RunState:
        """Resume a paused run, or cancel a pause not yet in effect; refused while the e-stop latches."""
        run = self._require_live(run_id)
        run.machine.accept(RunRequest.RESUME, pause_pending=run.pause_requested)
        if run.machine.state is RunState.PAUSED:
            if self.estop_latched:
                raise InvalidTransition(run.machine.state, RunState.RUNNING)
            run.resume.set()
        else:
            run.pause_requested = False
        return run.machine.state

    def abort(self, run_id: str, reason: str = "aborted by operator") -> RunState:
        run = self._require_live(run_id)
        run.machine.accept(RunRequest.ABORT)
        with self._cv:
            if run in self._queue:
                self._queue.remove(run)
                self.executor.recorder(run).set_state(RunState.ABORTED, reason)
                return run.machine.state
        run.abort_reason = reason
        run.signal()
        return run.machine.state

    def estop(self, reason: str) -> str | None:
        """E-stop from the request thread: flag the run, send the rig's ESTOP, then wake the worker.

        Returns the affected run id."""
        active = self._active
        if active is not None:
            active.abort_reason = f"e-stop: {reason}"
        self.rig.estop(reason)
        self.estop_latched = True
        self.estop_reason = reason
        if active is not None:
            active.signal()
        self.hub.publish("estop", {"reason": reason, "run_id": active.run_id if active else None})
        return active.run_id if active else None

    def reset(self) -> None:
        """Clear the e-stop latch and the rig's latched faults; queued runs may start again."""
        self.rig.reset_faults()
        with self._cv:
            self.estop_latched = False
            self.estop_reason = ""
            self._cv.notify_all()

    def _require_live(self, run_id: str) -> ActiveRun:
        run = self._runs.get(run_id)
        if run is None or run.machine.terminal:
            row = self.db.get_run(run_id)
            if row is None:
                raise KeyError(run_id)
            raise InvalidTransition(RunState(row["state"]), RunState.RUNNING)
        return run

    # rig callbacks (reader thread) ------------------------------------------------------------
    def _on_fault(self, fault: Fault) -> None:
        record = {"code": fault.code, "reason": fault.reason, "value": fault.value, "source": fault.source,
                  "fault_time": fault.time_s}
        active = self._active
        self.hub.publish("fault", {"run_id": active.run_id if active else None, **record})
        if active is None or active.machine.terminal:
            return
        if active.router is not None:
            active.router.emit("fault", dict(record))
        if fault.code not in NONFATAL_FAULT_CODES:
            active.fail(f"rig fault {fault.code}: {fault.reason}")

    # worker -------------------------------------------------------------------------------------
    def run_next(self) -> ActiveRun | None:
        """Execute the next queued run on this thread (the worker's body); None if none may start."""
        with self._cv:
            if self._stopping or self.estop_latched or not self._queue:
                return None
            run = self._queue.popleft()
            self._active = run
        try:
            self.executor.run(run)
        finally:
            self._active = None
        return run

    def _work(self) -> None:
        while True:
            with self._cv:
                while not self._stopping and (not self._queue or self.estop_latched):
                    self._cv.wait()
                if self._stopping:
                    return
            self.run_next()

    def _poll(self) -> None:
        """Keep the capture's voltage and temperature current (5 Hz, real time) while a run is active,
        from the rig's cached figures (the amplifier worker's poll and the latest RIG_STATUS: no serial I/O)."""
        while not self._stop_polling.wait(POLL_PERIOD_S):
            capture = self.feed.capture
            if capture is None:
                continue
            try:
                voltage_v = self.rig.last_measured_voltage_v
                if math.isfinite(voltage_v):
                    capture.voltage_v = voltage_v
                capture.damper_temperature_c = float(self.rig.status().damper_temperature_c)
            except Exception as exc:  # noqa: BLE001 - the step logic reports lost devices; the poller keeps polling
                log.debug("poll failed: %s", exc)
