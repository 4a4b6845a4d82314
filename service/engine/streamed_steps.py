"""Steps with an input pattern or a streamed reference.

``PatternInput`` (a mixin) plays the step's ``input`` command list (``CommandPlayer``) on the record
wait from the motion command on: the first command is set and settled before the motion, every
later one is sent when due (no settling wait) and listed in the document as ``voltage_commands``.

``PatternSineStep``: a sine step with an ``input``. ``StreamedStep``: the kinds the service streams
(triangle, random, multisine, playback): first voltage -> settle -> open the window and
``rig.play_setpoints(points, 1 ms)`` -> record the motion (``warmup_s`` discarded) until the window
is full or the rig reports the stream DONE -> hold. A stream FAULT fails the run; every exit that is
not the stream's end (hold, abort, fault, error) calls ``stop_setpoints`` before the executor's safe
state (0 V).
"""

from __future__ import annotations

import logging
from concurrent.futures import Future, ThreadPoolExecutor

from pzdrig.service.engine.capture import StepWindow
from pzdrig.service.engine.command_player import CommandPlayer, SentCommand
from pzdrig.service.engine.procedures import (
    LOOP_PERIOD_S,
    WAVEFORM_POLL_S,
    SineStep,
    StepContext,
    StepProcedure,
)
from pzdrig.service.engine.recorder import Document, RowValue
from pzdrig.service.engine.run import RunFailed
from pzdrig.service.sequence_limits import POINT_PERIOD_S
from pzdrig.service.sequence_motion import StreamedMotion
from pzdrig.service.sequences import SequenceStep

log = logging.getLogger(__name__)

STREAM_TAIL_S = 0.5  # window beyond the reference's duration: the buffer fill and the ramp to the first point
STREAM_DONE_MARGIN_S = 2.0


class PatternInput(StepProcedure):
    """The input pattern's commands on the step loop (mixed in before a concrete step class)."""

    def __init__(self, ctx: StepContext, index: int, step: SequenceStep) -> None:
        super().__init__(ctx, index, step)
        self.commands = step.voltage_schedule()
        self.first_voltage_v = self.commands[0][1]
        self.first_seq: int | None = None
        self.player: CommandPlayer | None = None
        self.progress_pool: ThreadPoolExecutor | None = None
        self.progress_writer: Future[None] | None = None
        self.progress_error: Exception | None = None

    def set_input(self) -> None:
        self.ctx.rig.set_voltage(self.first_voltage_v)
        capture = self.ctx.recorder.capture
        if capture is not None:
            self.first_seq = capture.command(self.first_voltage_v)

    def motion_begins(self, start_s: float) -> None:
        capture = self.ctx.recorder.capture
        first = SentCommand(self.first_voltage_v, self.first_seq, capture.last_time_s if capture else None, 0.0)
        self.player = CommandPlayer(self.commands, start_s, first)

    def wait_s(self) -> float:
        """20 ms, or less so that the wait wakes when the next command is due."""
        player = self._player()
        return min(LOOP_PERIOD_S, max(0.0, player.seconds_to_next(self.ctx.clock.monotonic())))

    def tick(self, now_s: float) -> None:
        """Send the command that is due and mark it in the capture."""
        player = self._player()
        due = player.due(now_s)
        if due is None:
            return
        voltage_v, late_s = due
        capture = self.ctx.recorder.capture
        try:
            self.ctx.rig.set_voltage(voltage_v)
        except Exception as exc:
            self.run.check()  # an abort or a rig fault (e.g. the e-stop that refused it) comes first
            raise RunFailed(f"steps[{self.index}].input: setting {voltage_v} V (command {player.next_index - 1}) "
                            f"failed: {type(exc).__name__}: {exc}") from exc
        seq = capture.command(voltage_v) if capture is not None else None
        player.record(SentCommand(voltage_v, seq, capture.last_time_s if capture else None, late_s))
        if self.run.stopping:
            self.run.check()  # an e-stop sent while this command was on its way: safe state at once

    def report_progress(self, window: StepWindow) -> None:
        """On a thread of its own: a database or file write (an fsync, tens of ms on a busy disk) must not
        delay a command. One at a time; the previous one's error is raised here."""
        if self.progress_writer is not None and not self.progress_writer.done():
            return
        self.raise_progress_error()
        if self.progress_pool is None:
            self.progress_pool = ThreadPoolExecutor(1, thread_name_prefix=f"step-{self.index}-progress")
        self.progress_writer = self.progress_pool.submit(super().report_progress, window)

    def raise_progress_error(self) -> None:
        writer, self.progress_writer = self.progress_writer, None
        if writer is not None:
            writer.result()

    def stop_recording(self) -> None:
        """Also waits for the progress thread; its error is raised by ``finish`` (never over another one)."""
        super().stop_recording()
        pool, self.progress_pool = self.progress_pool, None
        if pool is not None:
            pool.shutdown(wait=True)
            try:
                self.raise_progress_error()
            except Exception as exc:  # noqa: BLE001 - kept for finish(), which raises it
                self.progress_error = exc

    def finish(self) -> None:
        if self.progress_error is not None:
            raise self.progress_error
        super().finish()

    def document_extra(self) -> Document:
        player = self._player()
        doc: Document = {"voltage_commands": player.document(self.ctx.recorder.capture),
                         "input_timing": player.timing()}
        if self.step.input is not None:
            doc["input"] = self.step.input.model_dump(mode="json")
        return doc

    def _player(self) -> CommandPlayer:
        if self.player is None:
            raise RuntimeError(f"steps[{self.index}]: the input pattern is not playing")
        return self.player


class PatternSineStep(PatternInput, SineStep):
    """A sine step whose stack voltage follows the step's ``input`` while it moves."""


class StreamedStep(PatternInput):
    """A displacement reference streamed to the rig, one point per millisecond; see the module docstring."""

    def __init__(self, ctx: StepContext, index: int, step: SequenceStep) -> None:
        super().__init__(ctx, index, step)
        rate = self.run.sequence.sample_rate_hz
        self.points = self.motion.points(POINT_PERIOD_S)
        duration_s = (len(self.points) - 1) * POINT_PERIOD_S
        self.discard_samples = int(round(step.warmup_s * rate))
        self.record_samples = int(round((duration_s - step.warmup_s + STREAM_TAIL_S) * rate))
        self.stream_state = "IDLE"

    @property
    def motion(self) -> StreamedMotion:
        excitation = self.step.excitation
        if not isinstance(excitation, StreamedMotion):
            raise TypeError(f"steps[{self.index}]: a {excitation.kind} excitation is not streamed")
        return excitation

    def execute(self) -> None:
        """The step; any exit but the stream's end stops the streaming first (then the executor's safe state)."""
        try:
            super().execute()
        except BaseException:
            self.stop_stream()
            raise

    def move(self) -> None:
        self.open_window()
        try:
            self.ctx.rig.play_setpoints(self.points, POINT_PERIOD_S)
        except ValueError as exc:
            raise RunFailed(f"steps[{self.index}].excitation: the rig refused the reference: {exc}") from exc

    def motion_over(self) -> bool:
        """True once the rig played the last point; a stream FAULT fails the run."""
        progress = self.ctx.rig.setpoint_progress()
        self.stream_state = str(progress.state).upper()
        if self.stream_state == "FAULT":
            self.run.check()  # the rig's fault, if it arrived, names the reason
            raise RunFailed(f"steps[{self.index}]: setpoint stream FAULT after {progress.points_played}/"
                            f"{progress.points_total} points")
        return self.stream_state == "DONE"

    def wait_motion_done(self) -> None:
        """Until the stream is DONE (or the run stops); past the remaining points + 2 s it fails."""
        clock = self.ctx.clock
        deadline = clock.monotonic() + len(self.points) * POINT_PERIOD_S + STREAM_DONE_MARGIN_S
        while not self.run.stopping and not self.motion_over():
            if clock.monotonic() > deadline:
                raise RunFailed(f"steps[{self.index}]: the setpoint stream is {self.stream_state}, not DONE, "
                                f"{len(self.points) * POINT_PERIOD_S + STREAM_DONE_MARGIN_S:g} s after the window")
            clock.sleep(WAVEFORM_POLL_S)

    def abandon(self, mark: set[str]) -> None:
        self.stop_stream()
        super().abandon(mark)

    def stop_stream(self) -> None:
        try:
            self.ctx.rig.stop_setpoints()
        except Exception:  # noqa: BLE001 - the executor's safe state follows; this must not mask the cause
            log.exception("steps[%d]: stop_setpoints failed", self.index)

    def motion_fields(self) -> dict[str, RowValue]:
        peak_mm = float(abs(self.points).max()) * 1e3 if len(self.points) else 0.0
        return {"frequency_hz": 0.0, "amplitude_mm": round(peak_mm, 6), "offset_mm": 0.0}

    def document_extra(self) -> Document:
        doc = super().document_extra()
        doc.update({"kind": self.motion.kind, "warmup_s": self.step.warmup_s, "point_period_s": POINT_PERIOD_S,
                    "points": len(self.points), "duration_s": (len(self.points) - 1) * POINT_PERIOD_S,
                    "stream_state": self.stream_state})
        return doc

