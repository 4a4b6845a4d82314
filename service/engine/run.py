"""One run's live state: its state machine, the operator's flags, and the checks at each checkpoint.

Request threads set the flags (``pause_requested``, ``hold_requested``, ``abort_reason``) and a rig
fault or a failed store write sets ``failure``; both set ``wake`` (and ``resume``) so the worker sees
them at once. The worker calls ``check()`` at every checkpoint: an abort comes first, then a failure,
then a hold. ``reason`` is the reason of the latest state, kept in memory even when the database
could not record it (``db_error``).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path

from pzdrig.service.engine.capture import Capture
from pzdrig.service.engine.documents import DocumentRouter
from pzdrig.service.engine.states import RunState, RunStateMachine
from pzdrig.service.sequences import Sequence


class RunAborted(Exception):
    """The operator (or an e-stop, or the shutdown) aborted the run; the message is the reason."""


class RunFailed(Exception):
    """The run cannot go on; the message names the step, the value and the limit."""


class StepHeld(Exception):
    """The operator held the actuator: the step is abandoned and repeated on resume."""


@dataclass
class ActiveRun:
    run_id: str
    sequence: Sequence
    operator: str | None
    machine: RunStateMachine = field(default_factory=RunStateMachine)
    reason: str = ""                 # reason of the latest state
    pause_requested: bool = False
    hold_requested: bool = False
    abort_reason: str | None = None
    failure: str | None = None
    db_error: str | None = None      # "database write failed: ...": the first failed write of the run's rows
    resume: threading.Event = field(default_factory=threading.Event)
    wake: threading.Event = field(default_factory=threading.Event)
    step_index: int | None = None
    progress: float = 0.0            # 0..1 of the sequence's duration
    capture: Capture | None = None
    router: DocumentRouter | None = None
    directory: Path | None = None
    counter_gaps: int = 0
    missing_samples: int = 0

    @property
    def state(self) -> RunState:
        return self.machine.state

    @property
    def stopping(self) -> bool:
        """An abort or a failure is pending (the run ends at the next checkpoint)."""
        return self.abort_reason is not None or self.failure is not None

    def check(self) -> None:
        """Raise what is pending: ``RunAborted``, ``RunFailed`` or ``StepHeld`` (in that order)."""
        if self.abort_reason is not None:
            raise RunAborted(self.abort_reason)
        if self.failure is not None:
            raise RunFailed(self.failure)
        if self.hold_requested:
            raise StepHeld()

    def signal(self) -> None:
        """Wake the worker from any wait (a step's wait, a pause)."""
        self.wake.set()
        self.resume.set()

    def fail(self, reason: str) -> None:
        """Fail the run at the next checkpoint (the first failure's reason is kept)."""
        if self.failure is None:
            self.failure = reason
        self.signal()

    @property
    def view_reason(self) -> str:
        """The reason to show: the state's reason, led by the database error when the row missed it."""
        if self.db_error is None or self.db_error in self.reason:
            return self.reason
        return f"{self.db_error}; run {self.machine.state.value}: {self.reason}"
