"""The run engine: one run at a time on one rig, a FIFO queue, and every exit path safe.

A worker thread executes runs. Request threads only set flags (pause, hold, resume, abort) and
wake the worker, except ``estop`` which calls ``Rig.estop`` directly, bypassing the queue.
Each step: set voltage -> wait settled (+ temperature window) -> start sine (warm-up + recorded +
one run-out cycle) -> discard warm-up samples -> record samples -> wait for the rig to finish the
run-out cycle (it stops at the offset by itself) -> hold. A step with ``voltage_switch`` alternates
the setpoint during warm-up and recorded cycles (``voltage_switch.VoltageSchedule``, no settling wait)
and lists the commands in its step document. ``finally`` always calls ``Rig.safe_state``.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path
from typing import Any

import can

from service.engine.can_log import FrameTap
from service.engine.capture import Capture, CounterGap
from service.engine.documents import SAMPLE_DATA_KEYS, DocumentRouter
from service.engine.live import LiveHub
from service.engine.states import TERMINAL_STATES, InvalidTransition, RunState, RunStateMachine
from service.engine.store_failure import StoreFailureHandler
from service.engine.voltage_switch import VoltageSchedule
from service.sequences import Sequence
from service.storage.can_log_file import open_can_log
from service.storage.db import Database
from service.storage.durable import StoreWriteError
from service.storage.run_store import (
    RunJsonWriter,
    current_segment_names,
    discard_segments,
    mark_interrupted,
    run_dir,
)
from service.storage.segments import SegmentWriter

log = logging.getLogger(__name__)

NONFATAL_FAULT_CODES: frozenset[str] = frozenset()  # the rig trips on every fault it reports
MAX_WIRE_CYCLES = 4095
RUN_OUT_CYCLES = 1  # commanded after the recorded cycles, so the stop (and command latency) is never recorded
STALE_SAMPLES_S = 1.0
PROGRESS_PERIOD_S = 0.25
POLL_PERIOD_S = 0.2
LOOP_PERIOD_S = 0.02  # the step's wait loop wakes at least this often (checks, voltage switches)


class RunAborted(Exception):
    pass


class RunFailed(Exception):
    pass


class StepHeld(Exception):
    pass


def jsonable(value: Any) -> Any:
    """Pydantic models, dataclasses, enums -> plain JSON-able values."""
    if hasattr(value, "model_dump"):
        return value.model_dump(mode="json")
    if is_dataclass(value) and not isinstance(value, type):
        return {k: jsonable(v) for k, v in asdict(value).items()}
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if hasattr(value, "name") and hasattr(value, "value") and not isinstance(value, (str, int, float)):
        return value.name
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def state_name(value: Any) -> str:
    return str(getattr(value, "name", value)).upper()


@dataclass
class ActiveRun:
    run_id: str
    sequence: Sequence
    operator: str | None
    machine: RunStateMachine = field(default_factory=RunStateMachine)
    pause_requested: bool = False
    hold_requested: bool = False
    abort_reason: str | None = None
    failure: str | None = None
    resume: threading.Event = field(default_factory=threading.Event)
    wake: threading.Event = field(default_factory=threading.Event)
    step_index: int | None = None
    progress: float = 0.0
    capture: Capture | None = None
    router: DocumentRouter | None = None
    directory: Path | None = None
    can_log: Any = None
    counter_gaps: int = 0
    missing_samples: int = 0


class RunEngine:
    """Queue + worker over one ``Rig``; see the module docstring."""

    def __init__(self, rig: Any, db: Database, runs_dir: Path, hub: LiveHub, metadata: Callable[[], dict],
                 flush_period_s: float = 0.5, can_log_format: str = "blf", live_rate_hz: float = 20.0,
                 voltage_settle_timeout_s: float = 5.0) -> None:
        self.rig = rig
        self.db = db
        self.runs_dir = runs_dir
        self.hub = hub
        self._metadata = metadata
        self.flush_period_s = flush_period_s
        self.can_log_format = can_log_format
        self.live_rate_hz = live_rate_hz
        self.voltage_settle_timeout_s = voltage_settle_timeout_s
        self._queue: deque[ActiveRun] = deque()
        self._runs: dict[str, ActiveRun] = {}
        self._cv = threading.Condition()
        self._active: ActiveRun | None = None
        self._stopping = False
        self.estop_latched = False
        self.estop_reason = ""
        self.frame_tap = FrameTap(commit_period_s=flush_period_s)
        self._capture: Capture | None = None
        self.last_sample_host_s: float | None = None
        self._worker = threading.Thread(target=self._work, name="run-engine", daemon=True)
        self._poller = threading.Thread(target=self._poll, name="run-poller", daemon=True)

    # lifecycle ----------------------------------------------------------------------------------
    def start(self) -> list[str]:
        """Attach listeners, mark crashed runs interrupted, start worker threads."""
        interrupted = self.recover()
        self.rig.add_sample_listener(self._on_sample)
        self.rig.add_fault_listener(self._on_fault)
        self.rig.add_frame_listener(self.frame_tap)
        self._worker.start()
        self._poller.start()
        return interrupted

    def recover(self) -> list[str]:
        now = time.time()
        ids = self.db.mark_active_runs_interrupted()
        for row in self.db.query("SELECT id FROM runs WHERE state = 'queued'"):
            self.db.update_run(row["id"], state="interrupted", reason="service restarted before the run started",
                               stopped_at=now)
            ids.append(row["id"])
        for run_id in ids:
            mark_interrupted(run_dir(self.runs_dir, run_id), "service stopped during the run", now)
        return ids

    def shutdown(self, reason: str = "service shutdown") -> None:
        with self._cv:
            self._stopping = True
            for run in list(self._queue):
                self._set_state(run, RunState.ABORTED, reason)
            self._queue.clear()
            active = self._active
            if active is not None:
                active.abort_reason = reason
                active.wake.set()
                active.resume.set()
            self._cv.notify_all()
        self._worker.join(timeout=15.0)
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
        run = self._require_live(run_id)
        if run.machine.state not in (RunState.ARMING, RunState.RUNNING, RunState.PAUSED):
            raise InvalidTransition(run.machine.state, RunState.PAUSED)
        run.pause_requested = True
        return run.machine.state

    def hold(self, run_id: str) -> RunState:
        """Stop the actuator now; the step is repeated on resume."""
        run = self._require_live(run_id)
        if run.machine.state not in (RunState.RUNNING, RunState.PAUSED):
            raise InvalidTransition(run.machine.state, RunState.PAUSED)
        if run.machine.state is RunState.RUNNING:
            run.hold_requested = True
            self.rig.hold()
            run.wake.set()
        return run.machine.state

    def resume(self, run_id: str) -> RunState:
        run = self._require_live(run_id)
        if run.machine.state is RunState.PAUSED:
            if self.estop_latched:
                raise InvalidTransition(run.machine.state, RunState.RUNNING)
            run.resume.set()
        elif run.machine.state in (RunState.RUNNING, RunState.ARMING) and run.pause_requested:
            run.pause_requested = False
        else:
            raise InvalidTransition(run.machine.state, RunState.RUNNING)
        return run.machine.state

    def abort(self, run_id: str, reason: str = "aborted by operator") -> RunState:
        run = self._require_live(run_id)
        with self._cv:
            if run in self._queue:
                self._queue.remove(run)
                self._set_state(run, RunState.ABORTED, reason)
                return run.machine.state
        run.abort_reason = reason
        run.wake.set()
        run.resume.set()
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
            active.wake.set()
            active.resume.set()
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
    def _on_sample(self, sample: Any) -> None:
        self.last_sample_host_s = sample.host_time_s
        capture = self._capture
        if capture is not None:
            capture.on_sample(sample)

    def _on_fault(self, fault: Any) -> None:
        record = {"code": fault.code, "reason": fault.reason, "value": fault.value, "source": fault.source,
                  "fault_time": fault.time_s}
        active = self._active
        self.hub.publish("fault", {"run_id": active.run_id if active else None, **record})
        if active is None or active.machine.terminal:
            return
        if active.router is not None:
            active.router.emit("fault", dict(record))
        if fault.code not in NONFATAL_FAULT_CODES and active.failure is None:
            active.failure = f"rig fault {fault.code}: {fault.reason}"
            active.wake.set()
            active.resume.set()

    # worker -------------------------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            with self._cv:
                while not self._stopping and (not self._queue or self.estop_latched):
                    self._cv.wait()
                if self._stopping:
                    return
                run = self._queue.popleft()
                self._active = run
            try:
                self._execute(run)
            except Exception as exc:  # never lose the worker, never leave a run looking alive
                log.exception("run %s crashed the engine", run.run_id)
                self.rig.safe_state(f"run {run.run_id} engine error")
                if not run.machine.terminal:
                    try:
                        self._set_state(run, RunState.FAILED, f"engine error: {type(exc).__name__}: {exc}")
                    except Exception:
                        log.exception("marking run %s failed", run.run_id)
            finally:
                self._active = None

    def _poll(self) -> None:
        """Keep the capture's voltage and temperature current (5 Hz) while a run is active, from the
        rig's cached figures (the amplifier worker's poll and the latest RIG_STATUS: no serial I/O)."""
        while not self._stopping:
            capture = self._capture
            if capture is not None:
                try:
                    voltage_v = self.rig.last_measured_voltage_v
                    if math.isfinite(voltage_v):
                        capture.voltage_v = voltage_v
                    capture.damper_temperature_c = float(self.rig.status().damper_temperature_c)
                except Exception as exc:  # the step logic reports lost devices; keep polling
                    log.debug("poll failed: %s", exc)
            time.sleep(POLL_PERIOD_S)

    def _set_state(self, run: ActiveRun, target: RunState, reason: str = "") -> None:
        previous = run.machine.to(target)
        fields: dict[str, Any] = {"state": target.value, "reason": reason}
        if target is RunState.ARMING:
            fields["started_at"] = time.time()
        if target in TERMINAL_STATES:
            fields["stopped_at"] = time.time()
        self.db.update_run(run.run_id, **fields)
        self.hub.publish("state", {"run_id": run.run_id, "state": target.value, "previous": previous.value,
                                   "reason": reason})

    def _execute(self, run: ActiveRun) -> None:
        sequence = run.sequence
        directory = run_dir(self.runs_dir, run.run_id)
        directory.mkdir(parents=True, exist_ok=True)
        run.directory = directory
        store_failed = StoreFailureHandler(run, self.rig, self.hub)  # a failed write fails the run, rig safe
        writer = SegmentWriter(directory / "samples", self.flush_period_s, on_error=store_failed)
        router = DocumentRouter([RunJsonWriter(directory, on_error=store_failed),
                                 self.hub.document_subscriber(run.run_id)])
        run.router = router
        capture = Capture(writer, sequence.sample_rate_hz,
                          live=lambda data: self.hub.publish("sample", {"run_id": run.run_id, **data}),
                          live_rate_hz=self.live_rate_hz)
        run.capture = capture
        can_logger = run.can_log = open_can_log(directory / f"can.{self.can_log_format}")
        self.frame_tap.attach(can_logger, on_error=store_failed)
        final_state, reason = RunState.COMPLETED, "all steps recorded"
        self._set_state(run, RunState.ARMING)
        router.emit("start", self._start_document(run))
        router.emit("descriptor", {"name": "primary", "data_keys": SAMPLE_DATA_KEYS,
                                   "configuration": {"sample_rate_hz": sequence.sample_rate_hz},
                                   "segments": "samples/segment-NNNNN.parquet"})
        try:
            self._check(run)
            self.rig.reset_faults()
            self.rig.enable_hydraulics()
            self.rig.configure_sampling(sequence.sample_rate_hz)
            self._capture = capture
            self._check(run)
            self._set_state(run, RunState.RUNNING)
            for index, step in enumerate(sequence.steps):
                while True:
                    if run.pause_requested:
                        self._pause(run)
                    try:
                        self._run_step(run, index, step, writer, capture)
                        break
                    except StepHeld:
                        run.hold_requested = False
                        run.pause_requested = True
        except RunAborted as exc:
            final_state, reason = RunState.ABORTED, str(exc)
        except RunFailed as exc:
            final_state, reason = RunState.FAILED, str(exc)
        except StoreWriteError as exc:  # raised by a direct flush; already reported to store_failed
            final_state, reason = RunState.FAILED, run.failure or str(exc)
        except Exception as exc:  # a device error is a failed run, never a silent one
            log.exception("run %s failed", run.run_id)
            final_state, reason = RunState.FAILED, f"{type(exc).__name__}: {exc}"
        finally:
            self.rig.safe_state(f"run {run.run_id} {final_state.value}: {reason}")
            self._capture = None
            self.rig.flush_frame_listeners(0.5)  # the safe-state commands belong in this run's CAN log
            self.frame_tap.detach()
            self._finish(run, writer, capture, can_logger, final_state, reason)

    def _finish(self, run: ActiveRun, writer: SegmentWriter, capture: Capture, can_logger: can.Listener,
                final_state: RunState, reason: str) -> None:
        """Close files and write the stop document; each part is tried, the final state always set."""
        for what, action in (("CAN log", can_logger.stop), ("sample segments", writer.close),
                             ("counter gaps", lambda: self._emit_gaps(run, capture))):
            try:
                action()
            except Exception as exc:
                log.exception("closing %s of %s", what, run.run_id)
                if final_state is RunState.COMPLETED:
                    final_state, reason = RunState.FAILED, f"closing {what} failed: {type(exc).__name__}: {exc}"
        try:
            self.db.update_run(run.run_id, samples=writer.rows_written,
                               can_log_frames_flushed=getattr(can_logger, "frames_committed", 0))
            run.router.emit("stop", {"exit_status": final_state.value, "reason": reason,
                                     "num_samples": writer.rows_written, "counter_gaps": run.counter_gaps,
                                     "missing_samples": run.missing_samples})
        finally:
            self._set_state(run, final_state, reason)

    def _start_document(self, run: ActiveRun) -> dict[str, Any]:
        doc = dict(self._metadata())
        doc.update({
            "run_id": run.run_id,
            "plan_name": run.sequence.name,
            "operator": run.operator,
            "damper_id": run.sequence.damper_id,
            "sample_rate_hz": run.sequence.sample_rate_hz,
            "sequence": run.sequence.model_dump(mode="json"),
        })
        try:
            doc["rig_config"] = jsonable(self.rig.config_snapshot())
            doc["limits"] = jsonable(self.rig.limits)
        except Exception as exc:
            doc["rig_config_error"] = str(exc)
        return doc

    def _check(self, run: ActiveRun) -> None:
        if run.abort_reason is not None:
            raise RunAborted(run.abort_reason)
        if run.failure is not None:
            raise RunFailed(run.failure)
        if run.hold_requested:
            raise StepHeld()

    def _pause(self, run: ActiveRun) -> None:
        self.rig.hold()
        run.resume.clear()
        self._set_state(run, RunState.PAUSED, "paused by operator")
        while not run.resume.wait(0.1):
            self._check(run)
        run.resume.clear()
        self._check(run)
        run.pause_requested = False
        self._set_state(run, RunState.RUNNING, "resumed")

    def _emit_gaps(self, run: ActiveRun, capture: Capture) -> list[CounterGap]:
        gaps = capture.take_gaps()
        run.counter_gaps += len(gaps)
        run.missing_samples += sum(gap.missing for gap in gaps)
        for gap in gaps:
            run.router.emit("fault", {"code": "COUNTER_GAP", "source": "host", "value": gap.missing,
                                      "reason": f"{gap.missing} SAMPLE frame(s) missing after counter "
                                                f"{gap.after_counter} (expected +1)",
                                      "time_s": gap.time_s, "fault_time": gap.host_time_s})
        return gaps

    def _temperature(self) -> float | None:
        try:
            value = float(self.rig.status().damper_temperature_c)
        except Exception:
            return None
        return value if math.isfinite(value) else None

    def _wait_temperature(self, run: ActiveRun, index: int) -> None:
        window = run.sequence.temperature_window
        if window is None:
            return
        deadline = time.monotonic() + window.timeout_s
        while True:
            temperature = self._temperature()
            if temperature is not None and window.min_c <= temperature <= window.max_c:
                return
            if time.monotonic() > deadline:
                raise RunFailed(f"steps[{index}]: damper temperature {temperature} degC not inside "
                                f"[{window.min_c}, {window.max_c}] degC within timeout_s={window.timeout_s}")
            self.hub.publish("progress", {"run_id": run.run_id, "step": index, "progress": run.progress,
                                          "waiting": "temperature", "damper_temperature_c": temperature})
            run.wake.wait(0.5)
            self._check(run)

    def _run_step(self, run: ActiveRun, index: int, step: Any, writer: SegmentWriter, capture: Capture) -> None:
        sequence = run.sequence
        excitation = step.excitation
        run.step_index = index
        self.db.update_run(run.run_id, step_index=index)
        self._check(run)
        self.rig.set_voltage(step.voltage_v)
        try:
            measured_voltage_v = float(self.rig.wait_voltage_settled(timeout_s=self.voltage_settle_timeout_s))
        except TimeoutError as exc:
            raise RunFailed(f"steps[{index}].voltage_v={step.voltage_v} V: amplifier did not settle: {exc}") from exc
        capture.voltage_v = measured_voltage_v
        self._check(run)
        self._wait_temperature(run, index)
        temperature_start = self._temperature()
        if temperature_start is not None:
            capture.damper_temperature_c = temperature_start
        rate = sequence.sample_rate_hz
        discard = int(round(step.warmup_cycles * rate / excitation.frequency_hz))
        record = int(round(step.cycles * rate / excitation.frequency_hz))
        writer.flush()
        segments_before = current_segment_names(run.directory)
        start_time = time.time()
        total_cycles = step.warmup_cycles + step.cycles + RUN_OUT_CYCLES
        window = capture.begin_step(index, discard, record, not_before_s=time.monotonic())
        schedule = self._schedule(step, window.not_before_s)
        try:
            self.rig.start_sine(excitation.amplitude_mm * 1e-3, excitation.frequency_hz,
                                excitation.offset_mm * 1e-3,
                                cycles=total_cycles if total_cycles <= MAX_WIRE_CYCLES else 0)
            deadline = time.monotonic() + (discard + record) / rate * 1.25 + 5.0
            next_progress = 0.0
            while not window.done.wait(self._wait_s(schedule)):
                self._check(run)
                now = time.monotonic()
                if schedule is not None:
                    self._switch_voltage(run, index, schedule, capture, now)
                last = self.last_sample_host_s
                if last is None or now - last > STALE_SAMPLES_S:
                    if now - window.not_before_s > STALE_SAMPLES_S:
                        raise RunFailed(f"steps[{index}]: no SAMPLE frame for more than {STALE_SAMPLES_S} s")
                if now > deadline:
                    raise RunFailed(f"steps[{index}]: recorded {window.recorded}/{record} samples before the "
                                    f"deadline")
                if now >= next_progress:
                    next_progress = now + PROGRESS_PERIOD_S
                    self._publish_progress(run, index, window)
                    self._emit_gaps(run, capture)
        except StepHeld:
            capture.end_step()
            self.rig.hold()
            writer.flush()
            held = sorted(current_segment_names(run.directory) - segments_before)
            discard_segments(run.directory, held)
            self.db.upsert_step(run.run_id, self._step_row(index, step, "held", window, start_time,
                                                           temperature_start, None))
            raise
        except BaseException:
            capture.end_step()
            raise
        capture.end_step()
        if total_cycles <= MAX_WIRE_CYCLES:
            self._wait_waveform_done(run, excitation.frequency_hz)
        self.rig.hold()
        writer.flush()
        if run.abort_reason is not None or run.failure is not None:
            self._check(run)  # the recorded data stay; the step document is not written
        self._emit_gaps(run, capture)
        temperature_end = self._temperature()
        row = self._step_row(index, step, "completed", window, start_time, temperature_start, temperature_end)
        self.db.upsert_step(run.run_id, row)
        run.router.emit("step", {
            "index": index, "voltage_v": step.voltage_v, "voltage_measured_v": measured_voltage_v,
            "frequency_hz": excitation.frequency_hz, "amplitude_mm": excitation.amplitude_mm,
            "offset_mm": excitation.offset_mm, "warmup_cycles": step.warmup_cycles, "cycles": step.cycles,
            "start_time": start_time, "stop_time": row["stop_time_s"],
            "damper_temperature_start_c": temperature_start, "damper_temperature_end_c": temperature_end,
            "samples": window.recorded, "discarded_samples": window.discarded,
            "first_time_s": window.first_time_s, "last_time_s": window.last_time_s,
            **self._switch_document(step, schedule, window.motion_time_s),
        })
        run.progress = sum(s.duration_s for s in sequence.steps[: index + 1]) / sequence.duration_s
        self._publish_progress(run, index, None)

    @staticmethod
    def _schedule(step: Any, start_s: float) -> VoltageSchedule | None:
        """The switching schedule of ``step`` (None without ``voltage_switch``); its first command is
        the step's voltage, already set and settled (its time is set with the step document)."""
        switch = step.voltage_switch
        if switch is None:
            return None
        schedule = VoltageSchedule(step.voltage_v, switch.voltage_v, switch.half_period_s, start_s)
        schedule.record(step.voltage_v, None)
        return schedule

    @staticmethod
    def _wait_s(schedule: VoltageSchedule | None) -> float:
        """The wait loop's sleep: 20 ms, or less so that the loop wakes when the next switch is due."""
        if schedule is None:
            return LOOP_PERIOD_S
        return min(LOOP_PERIOD_S, max(0.0, schedule.seconds_to_next(time.monotonic())))

    def _switch_voltage(self, run: ActiveRun, index: int, schedule: VoltageSchedule, capture: Capture,
                        now: float) -> None:
        """Send the setpoint that is due (no settling wait) and record it on the samples' clock."""
        voltage_v = schedule.due(now)
        if voltage_v is None:
            return
        time_s = capture.last_time_s  # read before the command: the switch is at or after this sample
        try:
            self.rig.set_voltage(voltage_v)
        except Exception as exc:
            self._check(run)  # an abort or a rig fault (e.g. the e-stop that refused it) comes first
            raise RunFailed(f"steps[{index}].voltage_switch: setting {voltage_v} V (switch {schedule.index}) "
                            f"failed: {type(exc).__name__}: {exc}") from exc
        schedule.record(voltage_v, time_s)
        if run.abort_reason is not None or run.failure is not None:
            self._check(run)  # an e-stop sent while this command was on its way: safe state at once

    @staticmethod
    def _switch_document(step: Any, schedule: VoltageSchedule | None, motion_time_s: float | None) -> dict[str, Any]:
        """The step document's switching keys (none for a step without ``voltage_switch``); the first
        command is timed at the step's first sample after the sine command, ``motion_time_s``."""
        if schedule is None:
            return {}
        commands = [dict(command) for command in schedule.commands]
        commands[0]["time_s"] = motion_time_s
        return {"voltage_switch": step.voltage_switch.model_dump(mode="json"), "voltage_commands": commands}

    @staticmethod
    def _step_row(index: int, step: Any, state: str, window: Any, start_time: float,
                  temperature_start: float | None, temperature_end: float | None) -> dict[str, Any]:
        return {"step_index": index, "voltage_v": step.voltage_v, "frequency_hz": step.excitation.frequency_hz,
                "amplitude_mm": step.excitation.amplitude_mm, "offset_mm": step.excitation.offset_mm,
                "cycles": step.cycles, "state": state, "samples": window.recorded, "start_time_s": start_time,
                "stop_time_s": time.time(), "damper_temperature_start_c": temperature_start,
                "damper_temperature_end_c": temperature_end}

    def _wait_waveform_done(self, run: ActiveRun, frequency_hz: float) -> None:
        """Let the rig finish its run-out cycle (it stops at the offset by itself); an abort or a
        fault ends the wait at once (a hold has already stopped the actuator)."""
        deadline = time.monotonic() + (1 + RUN_OUT_CYCLES) / frequency_hz + 2.0
        while time.monotonic() < deadline:
            if run.abort_reason is not None or run.failure is not None:
                return
            try:
                if state_name(self.rig.status().state) != "RUNNING":
                    return
            except Exception:
                return
            time.sleep(0.02)

    def _publish_progress(self, run: ActiveRun, index: int, window: Any) -> None:
        sequence = run.sequence
        done_s = sum(s.duration_s for s in sequence.steps[:index])
        if window is not None:
            total = window.discard_samples + window.record_samples
            fraction = (window.discarded + window.recorded) / total if total else 1.0
            done_s += fraction * sequence.steps[index].duration_s
            run.progress = min(1.0, done_s / sequence.duration_s)
        on_disk = {"samples": run.capture.writer.rows_written} if run.capture else {}
        if run.can_log is not None:
            on_disk["can_log_frames_flushed"] = run.can_log.frames_committed
        self.db.update_run(run.run_id, progress=run.progress, **on_disk)  # what a crash would leave
        self.hub.publish("progress", {"run_id": run.run_id, "step": index, "steps_total": len(sequence.steps),
                                      "progress": run.progress,
                                      "samples_recorded": run.capture.samples_recorded if run.capture else 0})
