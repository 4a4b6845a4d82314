"""The run state machine as an explicit transition table, and the operator's requests on it.

queued -> arming -> running <-> paused -> completed | aborted | failed | interrupted

A request (pause, hold, resume, abort) is accepted in the states ``REQUESTS`` lists and leads to its
target state (at once, or at the engine's next checkpoint); anywhere else it is refused with
``InvalidTransition`` (the API answers 409).
"""

from __future__ import annotations

from enum import StrEnum


class RunState(StrEnum):
    QUEUED = "queued"
    ARMING = "arming"
    RUNNING = "running"
    PAUSED = "paused"
    COMPLETED = "completed"
    ABORTED = "aborted"
    FAILED = "failed"
    INTERRUPTED = "interrupted"


TERMINAL_STATES = frozenset({RunState.COMPLETED, RunState.ABORTED, RunState.FAILED, RunState.INTERRUPTED})

TRANSITIONS: dict[RunState, frozenset[RunState]] = {
    RunState.QUEUED: frozenset({RunState.ARMING, RunState.ABORTED, RunState.INTERRUPTED}),
    RunState.ARMING: frozenset({RunState.RUNNING, RunState.ABORTED, RunState.FAILED, RunState.INTERRUPTED}),
    RunState.RUNNING: frozenset({RunState.PAUSED, RunState.COMPLETED, RunState.ABORTED, RunState.FAILED,
                                 RunState.INTERRUPTED}),
    RunState.PAUSED: frozenset({RunState.RUNNING, RunState.ABORTED, RunState.FAILED, RunState.INTERRUPTED}),
    RunState.COMPLETED: frozenset(),
    RunState.ABORTED: frozenset(),
    RunState.FAILED: frozenset(),
    RunState.INTERRUPTED: frozenset(),
}


class InvalidTransition(RuntimeError):
    """A state change the table does not allow (the API answers 409)."""

    def __init__(self, current: RunState, target: RunState) -> None:
        allowed = ", ".join(sorted(TRANSITIONS[current])) or "none (terminal)"
        super().__init__(f"run is {current}; cannot go to {target} (allowed: {allowed})")
        self.current = current
        self.target = target


class RunRequest(StrEnum):
    PAUSE = "pause"    # at the end of the current step
    HOLD = "hold"      # the actuator holds now; the step is repeated on resume
    RESUME = "resume"
    ABORT = "abort"


REQUESTS: dict[RunRequest, tuple[frozenset[RunState], RunState]] = {
    RunRequest.PAUSE: (frozenset({RunState.ARMING, RunState.RUNNING, RunState.PAUSED}), RunState.PAUSED),
    RunRequest.HOLD: (frozenset({RunState.RUNNING, RunState.PAUSED}), RunState.PAUSED),
    RunRequest.RESUME: (frozenset({RunState.PAUSED}), RunState.RUNNING),
    RunRequest.ABORT: (frozenset({RunState.QUEUED, RunState.ARMING, RunState.RUNNING, RunState.PAUSED}),
                       RunState.ABORTED),
}
"""Request -> (the states that accept it, the state it leads to)."""

RESUME_CANCELS_PAUSE = frozenset({RunState.ARMING, RunState.RUNNING})
"""A resume before a requested pause took effect cancels the pause (the run stays in its state)."""


def check_request(current: RunState, request: RunRequest, pause_pending: bool = False) -> RunState:
    """The state ``request`` leads to from ``current`` (``current`` itself for a resume that cancels a
    pending pause); ``InvalidTransition`` where the table refuses it."""
    accepted, target = REQUESTS[request]
    if request is RunRequest.RESUME and pause_pending and current in RESUME_CANCELS_PAUSE:
        return current
    if current not in accepted:
        raise InvalidTransition(current, target)
    return target


def check_transition(current: RunState, target: RunState) -> None:
    if target not in TRANSITIONS[current]:
        raise InvalidTransition(current, target)


class RunStateMachine:
    """Holds one run's state; ``to()`` enforces the table and returns the previous state."""

    def __init__(self, state: RunState = RunState.QUEUED) -> None:
        self.state = state

    def to(self, target: RunState) -> RunState:
        check_transition(self.state, target)
        previous, self.state = self.state, target
        return previous

    def accept(self, request: RunRequest, pause_pending: bool = False) -> RunState:
        """Check ``request`` against the table (``check_request``); the state it leads to."""
        return check_request(self.state, request, pause_pending)

    @property
    def terminal(self) -> bool:
        return self.state in TERMINAL_STATES
