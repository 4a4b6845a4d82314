"""One run's records: its documents (run.json + live events), DB rows, sample segments and CAN log.

``open`` creates them in order (run directory, documents, segments + capture, CAN log) and ``close``
closes every one that was opened, whatever happened in between (a CAN log that cannot be created
leaves no segment flush thread running). A failed write of a file store is the run's failure
(``StoreFailureHandler``: rig safe at once). A failed database write is ``DatabaseWriteError``
("database write failed: ..."): the run fails, and its terminal state and reason stay true in
memory (``ActiveRun.state``/``view_reason``) when the row cannot be written.
"""

from __future__ import annotations

import contextlib
import logging
import sqlite3
from collections.abc import Callable, Mapping
from pathlib import Path

from pzdrig.service.engine.can_log import FrameTap
from pzdrig.service.engine.capture import Capture, CounterGap, StepWindow
from pzdrig.service.engine.documents import SAMPLE_DATA_KEYS, DocumentRouter
from pzdrig.service.engine.live import LiveHub
from pzdrig.service.engine.ports import Clock, RigPort
from pzdrig.service.engine.run import ActiveRun
from pzdrig.service.engine.states import TERMINAL_STATES, RunState
from pzdrig.service.engine.store_failure import StoreFailureHandler
from pzdrig.service.jsonable import jsonable
from pzdrig.service.storage.can_log_file import DurableASCWriter, DurableBLFWriter, open_can_log
from pzdrig.service.storage.db import Database
from pzdrig.service.storage.run_store import RunJsonWriter, current_segment_names, discard_segments, run_dir
from pzdrig.service.storage.segments import SegmentWriter

log = logging.getLogger(__name__)

Document = dict[str, object]
RowValue = str | int | float | None


class DatabaseWriteError(Exception):
    """SQLite refused a write of the run's rows; the message starts with "database write failed: "."""


class Recorder:
    """Every record of one run; ``capture`` is the sample path the engine feeds once sampling is on."""

    def __init__(self, run: ActiveRun, db: Database, hub: LiveHub, rig: RigPort, clock: Clock, runs_dir: Path,
                 frame_tap: FrameTap, metadata: Callable[[], Mapping[str, object]], flush_period_s: float,
                 can_log_format: str, live_rate_hz: float) -> None:
        self.run = run
        self.db = db
        self.hub = hub
        self.rig = rig
        self.clock = clock
        self.directory = run_dir(runs_dir, run.run_id)
        self.frame_tap = frame_tap
        self.metadata = metadata
        self.flush_period_s = flush_period_s
        self.can_log_format = can_log_format
        self.live_rate_hz = live_rate_hz
        self.store_failed = StoreFailureHandler(run, rig, hub)  # a failed file write fails the run, rig safe
        self.router: DocumentRouter | None = None
        self.writer: SegmentWriter | None = None
        self.capture: Capture | None = None
        self.can_log: DurableBLFWriter | DurableASCWriter | None = None

    # opening ------------------------------------------------------------------------------------
    def open(self) -> None:
        """Directory, documents (start, descriptor), segments + capture, CAN log: in this order."""
        run = self.run
        self.directory.mkdir(parents=True, exist_ok=True)
        run.directory = self.directory
        self.router = run.router = DocumentRouter([RunJsonWriter(self.directory, on_error=self.store_failed),
                                                   self.hub.document_subscriber(run.run_id)])
        self.router.emit("start", self._start_document())
        self.router.emit("descriptor", {"name": "primary", "data_keys": SAMPLE_DATA_KEYS,
                                        "configuration": {"sample_rate_hz": run.sequence.sample_rate_hz},
                                        "segments": "samples/segment-NNNNN.parquet"})
        self.writer = SegmentWriter(self.directory / "samples", self.flush_period_s, on_error=self.store_failed)
        self.capture = run.capture = Capture(self.writer, run.sequence.sample_rate_hz, live=self._live_sample,
                                             live_rate_hz=self.live_rate_hz)
        self.can_log = open_can_log(self.directory / f"can.{self.can_log_format}")
        self.frame_tap.attach(self.can_log, on_error=self.store_failed)

    def _live_sample(self, data: dict[str, float]) -> None:
        """A decimated sample to the live events; NaN (monitor off, no poll yet) as null: valid JSON."""
        self.hub.publish("sample", {"run_id": self.run.run_id, **jsonable(data)})

    def _start_document(self) -> Document:
        run = self.run
        doc: Document = dict(self.metadata())
        doc.update({"run_id": run.run_id, "plan_name": run.sequence.name, "operator": run.operator,
                    "damper_id": run.sequence.damper_id, "sample_rate_hz": run.sequence.sample_rate_hz,
                    "sequence": run.sequence.model_dump(mode="json")})
        try:
            doc["rig_config"] = jsonable(self.rig.config_snapshot())
            doc["limits"] = jsonable(self.rig.limits)
        except Exception as exc:  # noqa: BLE001 - a config snapshot failing is recorded in the document
            doc["rig_config_error"] = str(exc)
        return doc

    # state and DB rows --------------------------------------------------------------------------
    def set_state(self, target: RunState, reason: str = "") -> None:
        """Move the run's state machine, record the row, publish the change. A terminal state stays
        true in memory when the row cannot be written; any other failed write raises."""
        run = self.run
        previous = run.machine.to(target)
        run.reason = reason
        fields: dict[str, RowValue] = {"state": target.value, "reason": reason}
        if target is RunState.ARMING:
            fields["started_at"] = self.clock.time()
        if target in TERMINAL_STATES:
            fields["stopped_at"] = self.clock.time()
        try:
            self.update_row(**fields)
        except DatabaseWriteError:
            if target not in TERMINAL_STATES:
                raise
            log.error("run %s is %s (%s); its database row could not record it", run.run_id, target.value, reason)
        finally:
            self.hub.publish("state", {"run_id": run.run_id, "state": target.value, "previous": previous.value,
                                       "reason": reason})

    def update_row(self, **fields: RowValue) -> None:
        """Update the run's DB row; ``DatabaseWriteError`` if SQLite refuses it."""
        self._db_write(lambda: self.db.update_run(self.run.run_id, **fields))

    def _db_write(self, write: Callable[[], None]) -> None:
        try:
            write()
        except sqlite3.Error as exc:
            message = f"database write failed: {exc}"
            if self.run.db_error is None:
                self.run.db_error = message
            log.error("run %s: %s", self.run.run_id, message)
            raise DatabaseWriteError(message) from exc

    # steps --------------------------------------------------------------------------------------
    def step_begins(self, index: int) -> None:
        self.run.step_index = index
        self.update_row(step_index=index)

    def mark_segments(self) -> set[str]:
        """Flush the buffered samples; the names of the segments on disk now."""
        self._writer().flush()
        return current_segment_names(self.directory)

    def discard_since(self, mark: set[str]) -> None:
        """Flush, then move the segments written since ``mark`` out of the run's data (a held step)."""
        self._writer().flush()
        discard_segments(self.directory, sorted(current_segment_names(self.directory) - mark))

    def flush_samples(self) -> None:
        self._writer().flush()

    def step_row(self, row: Mapping[str, RowValue]) -> None:
        """Insert or replace the step's DB row (``Database.upsert_step`` columns)."""
        self._db_write(lambda: self.db.upsert_step(self.run.run_id, dict(row)))

    def step_document(self, doc: Document) -> None:
        self._router().emit("step", doc)

    def emit_gaps(self) -> list[CounterGap]:
        """Counter gaps the capture saw since the last call, as COUNTER_GAP fault documents."""
        run = self.run
        gaps = self._capture().take_gaps()
        run.counter_gaps += len(gaps)
        run.missing_samples += sum(gap.missing for gap in gaps)
        for gap in gaps:
            self._router().emit("fault", {"code": "COUNTER_GAP", "source": "host", "value": gap.missing,
                                          "reason": f"{gap.missing} SAMPLE frame(s) missing after counter "
                                                    f"{gap.after_counter} (expected +1)",
                                          "time_s": gap.time_s, "fault_time": gap.host_time_s})
        return gaps

    def progress(self, index: int, window: StepWindow | None) -> None:
        """Progress of the run (0..1, from the step's window when given) to the DB row, with what is on
        disk (what a crash would leave), and to the live events."""
        run, sequence = self.run, self.run.sequence
        if window is not None:
            done_s = sum(s.duration_s for s in sequence.steps[:index])
            total = window.discard_samples + window.record_samples
            fraction = (window.discarded + window.recorded) / total if total else 1.0
            done_s += fraction * sequence.steps[index].duration_s
            run.progress = min(1.0, done_s / sequence.duration_s)
        on_disk: dict[str, RowValue] = {"samples": self.writer.rows_written} if self.writer else {}
        if self.can_log is not None:
            on_disk["can_log_frames_flushed"] = self.can_log.frames_committed
        self.update_row(progress=run.progress, **on_disk)
        self.hub.publish("progress", {"run_id": run.run_id, "step": index, "steps_total": len(sequence.steps),
                                      "progress": run.progress,
                                      "samples_recorded": self.capture.samples_recorded if self.capture else 0})

    def waiting(self, index: int, what: str, **values: float | None) -> None:
        """A live progress event while a step waits (e.g. for the temperature window)."""
        self.hub.publish("progress", {"run_id": self.run.run_id, "step": index, "progress": self.run.progress,
                                      "waiting": what, **values})

    # closing ------------------------------------------------------------------------------------
    def close(self, final_state: RunState, reason: str) -> None:
        """Close every store that was opened (each tried), write the stop document, set the final state.

        A store that fails to close turns a completed run into a failed one, naming the store."""
        self.frame_tap.detach()  # writes what is queued (the safe-state commands) to the CAN log
        parts: list[tuple[str, Callable[[], object]]] = []
        if self.can_log is not None:
            parts.append(("CAN log", self.can_log.stop))
        if self.writer is not None:
            parts.append(("sample segments", self.writer.close))
        if self.capture is not None and self.router is not None:
            parts.append(("counter gaps", self.emit_gaps))
        for what, action in parts:
            try:
                action()
            except Exception as exc:
                log.exception("closing %s of %s", what, self.run.run_id)
                if final_state is RunState.COMPLETED:
                    final_state, reason = RunState.FAILED, f"closing {what} failed: {type(exc).__name__}: {exc}"
        samples = self.writer.rows_written if self.writer is not None else 0
        with contextlib.suppress(DatabaseWriteError):  # logged; the state below is kept in memory all the same
            self.update_row(samples=samples, can_log_frames_flushed=self.can_log.frames_committed if self.can_log
                            else 0)
        try:
            if self.router is not None:
                self.router.emit("stop", {"exit_status": final_state.value, "reason": reason, "num_samples": samples,
                                          "counter_gaps": self.run.counter_gaps,
                                          "missing_samples": self.run.missing_samples})
        finally:
            self.set_state(final_state, reason)

    # parts that exist once open() got that far ------------------------------------------------
    def _writer(self) -> SegmentWriter:
        if self.writer is None:
            raise RuntimeError(f"run {self.run.run_id}: the sample segments are not open")
        return self.writer

    def _capture(self) -> Capture:
        if self.capture is None:
            raise RuntimeError(f"run {self.run.run_id}: the capture is not open")
        return self.capture

    def _router(self) -> DocumentRouter:
        if self.router is None:
            raise RuntimeError(f"run {self.run.run_id}: the run documents are not open")
        return self.router
