"""MonitorWatch: what a SAMPLE without its SAMPLE_MONITOR frame does (the actuator's ``on_monitor_gap``).

Policy (reader thread): the sample goes on with NaN stack voltage, current and setpoint. The first
sample of a run of missing monitor frames is recorded as host fault MONITOR_GAP with its counter,
without a trip (``Interlocks.note``; the fault listeners hear it); at most ``max_notes`` such records
until the next ``reset()``, then only ``gaps`` counts. ``MONITOR_LOST_SAMPLES`` samples in a row
without a monitor frame trip MONITOR_LOST (safe state): the monitor is gone, not a frame lost.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

from pzdrig.rig.interlocks import Interlocks
from pzdrig.rig.records import Fault, FaultCode

MONITOR_LOST_SAMPLES = 10
"""Consecutive SAMPLEs without their monitor frame that trip MONITOR_LOST."""


class MonitorWatch:
    """``watch(counter, missing_in_a_row)``; see the module docstring."""

    def __init__(self, interlocks: Interlocks, listeners: Callable[[], list[Callable[[Fault], None]]],
                 max_notes: int = 100) -> None:
        self.interlocks = interlocks
        self.listeners = listeners
        self.max_notes = max_notes
        self.notes = 0
        self.gaps = 0

    def reset(self) -> None:
        self.notes = 0

    def __call__(self, counter: int, missing_in_a_row: int) -> None:
        self.gaps += 1
        if missing_in_a_row == 1 and self.notes < self.max_notes:
            self.notes += 1
            fault = self.interlocks.note(
                FaultCode.MONITOR_GAP, f"SAMPLE {counter} came without its SAMPLE_MONITOR frame (monitor on): stack "
                f"voltage, current and setpoint are NaN for it (trips MONITOR_LOST at {MONITOR_LOST_SAMPLES} in a row)",
                float(counter))
            for cb in self.listeners():
                with contextlib.suppress(Exception):  # a listener must not stop the reader
                    cb(fault)
        if missing_in_a_row == MONITOR_LOST_SAMPLES:
            self.interlocks.report(
                FaultCode.MONITOR_LOST, f"{missing_in_a_row} SAMPLEs in a row without their SAMPLE_MONITOR frame "
                f"(last counter {counter}; limit {MONITOR_LOST_SAMPLES - 1})", float(missing_in_a_row))
