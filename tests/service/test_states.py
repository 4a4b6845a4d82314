"""Run state machine: every (from, to) pair against the transition table."""

from __future__ import annotations

import itertools

import pytest
from pzdrig.service.engine.states import TERMINAL_STATES, InvalidTransition, RunState, RunStateMachine

ALLOWED = {
    ("queued", "arming"), ("queued", "aborted"), ("queued", "interrupted"),
    ("arming", "running"), ("arming", "aborted"), ("arming", "failed"), ("arming", "interrupted"),
    ("running", "paused"), ("running", "completed"), ("running", "aborted"), ("running", "failed"),
    ("running", "interrupted"),
    ("paused", "running"), ("paused", "aborted"), ("paused", "failed"), ("paused", "interrupted"),
}


@pytest.mark.parametrize(("source", "target"), list(itertools.product(RunState, RunState)))
def test_transition_table(source: RunState, target: RunState) -> None:
    machine = RunStateMachine(source)
    if (source.value, target.value) in ALLOWED:
        assert machine.to(target) is source
        assert machine.state is target
    else:
        with pytest.raises(InvalidTransition, match=f"run is {source.value}; cannot go to {target.value}"):
            machine.to(target)
        assert machine.state is source


def test_terminal_states() -> None:
    assert {s.value for s in TERMINAL_STATES} == {"completed", "aborted", "failed", "interrupted"}
    assert all(RunStateMachine(s).terminal for s in TERMINAL_STATES)
