"""Runs one run on the calling thread: arm, then each step's procedure, then finish; rig safe on every exit.

``execute``: ``arming`` -> the recorder opens its stores and writes the start documents -> faults
reset, hydraulics on, sampling configured -> ``running`` -> each step (a pause requested takes effect
before the next step: the actuator holds, ``paused`` until resumed; a held step is repeated after
the pause) -> ``completed``; an abort is ``aborted``, a rig fault, a failed store or database write
or any error ``failed`` with its reason. ``finally`` always puts the rig in its safe state and closes
every store the recorder opened.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from pzdrig.service.engine.can_log import FrameTap
from pzdrig.service.engine.capture import SampleFeed
from pzdrig.service.engine.live import LiveHub
from pzdrig.service.engine.ports import Clock, RigPort
from pzdrig.service.engine.procedures import StepContext
from pzdrig.service.engine.recorder import DatabaseWriteError, Recorder
from pzdrig.service.engine.run import ActiveRun, RunAborted, RunFailed, StepHeld
from pzdrig.service.engine.states import RunState
from pzdrig.service.engine.step_kinds import procedure_for
from pzdrig.service.sequence_limits import LINK_SAMPLE_RATE_MAX_HZ
from pzdrig.service.storage.db import Database
from pzdrig.service.storage.durable import StoreWriteError

log = logging.getLogger(__name__)

PAUSE_POLL_S = 0.1


@dataclass(frozen=True)
class EngineOptions:
    flush_period_s: float = 0.5          # segments and CAN log reach the disk at least this often, s (<= 1)
    can_log_format: str = "blf"          # "blf" or "asc"
    live_rate_hz: float = 20.0           # decimated samples to the live events, Hz
    voltage_settle_timeout_s: float = 5.0
    link_sample_rate_hz: float = LINK_SAMPLE_RATE_MAX_HZ  # the link's ceiling; halved with the monitor on, Hz


class Executor:
    """Executes runs one at a time on one rig (called from the engine's worker thread)."""

    def __init__(self, rig: RigPort, db: Database, hub: LiveHub, runs_dir: Path, frame_tap: FrameTap,
                 feed: SampleFeed, clock: Clock, metadata: Callable[[], Mapping[str, object]],
                 options: EngineOptions) -> None:
        self.rig = rig
        self.db = db
        self.hub = hub
        self.runs_dir = runs_dir
        self.frame_tap = frame_tap
        self.feed = feed
        self.clock = clock
        self.metadata = metadata
        self.options = options

    def recorder(self, run: ActiveRun) -> Recorder:
        """The records of ``run`` (opens nothing until ``Recorder.open``)."""
        options = self.options
        return Recorder(run, self.db, self.hub, self.rig, self.clock, self.runs_dir, self.frame_tap, self.metadata,
                        options.flush_period_s, options.can_log_format, options.live_rate_hz)

    def run(self, run: ActiveRun) -> None:
        """``execute``, guarded: an error of the engine itself still leaves the rig safe and the run failed."""
        try:
            self.execute(run)
        except Exception as exc:  # never lose the worker, never leave a run looking alive
            log.exception("run %s crashed the engine", run.run_id)
            self.rig.safe_state(f"run {run.run_id} engine error")
            if not run.machine.terminal:
                try:
                    self.recorder(run).set_state(RunState.FAILED, f"engine error: {type(exc).__name__}: {exc}")
                except Exception:
                    log.exception("marking run %s failed", run.run_id)

    def execute(self, run: ActiveRun) -> None:
        recorder = self.recorder(run)
        final_state, reason = RunState.COMPLETED, "all steps recorded"
        try:
            recorder.set_state(RunState.ARMING)
            recorder.open()
            run.check()
            self.rig.reset_faults()
            self.rig.enable_hydraulics()
            sequence = run.sequence
            self.rig.configure_sampling(sequence.sample_rate_hz,
                                        monitor=sequence.monitor_on(self.options.link_sample_rate_hz))
            self.feed.capture = recorder.capture
            run.check()
            recorder.set_state(RunState.RUNNING)
            self._steps(StepContext(run, self.rig, self.clock, recorder, self.feed,
                                    self.options.voltage_settle_timeout_s))
        except RunAborted as exc:
            final_state, reason = RunState.ABORTED, str(exc)
        except RunFailed as exc:
            final_state, reason = RunState.FAILED, str(exc)
        except StoreWriteError as exc:  # a direct flush, or a store that could not be created
            final_state, reason = RunState.FAILED, run.failure or str(exc)
        except DatabaseWriteError as exc:  # after a store failure (the same full disk) that one is the reason
            final_state, reason = RunState.FAILED, run.failure or str(exc)
            log.error("run %s failed: %s", run.run_id, reason)
        except Exception as exc:  # a device error is a failed run, never a silent one
            log.exception("run %s failed", run.run_id)
            final_state, reason = RunState.FAILED, f"{type(exc).__name__}: {exc}"
        finally:
            self.rig.safe_state(f"run {run.run_id} {final_state.value}: {reason}")
            self.feed.capture = None
            self.rig.flush_frame_listeners(0.5)  # the safe-state commands belong in this run's CAN log
            recorder.close(final_state, reason)

    def _steps(self, ctx: StepContext) -> None:
        run = ctx.run
        for index, step in enumerate(run.sequence.steps):
            procedure = procedure_for(step)
            while True:
                if run.pause_requested:
                    self._pause(ctx)
                try:
                    procedure(ctx, index, step).execute()
                    break
                except StepHeld:  # the step is repeated once the operator resumes
                    run.hold_requested = False
                    run.pause_requested = True

    def _pause(self, ctx: StepContext) -> None:
        """Hold the actuator and stay ``paused`` until resumed (an abort or a failure ends the run)."""
        run = ctx.run
        self.rig.hold()
        run.resume.clear()
        ctx.recorder.set_state(RunState.PAUSED, "paused by operator")
        while not self.clock.wait(run.resume, PAUSE_POLL_S):
            run.check()
        run.resume.clear()
        run.check()
        run.pause_requested = False
        ctx.recorder.set_state(RunState.RUNNING, "resumed")
