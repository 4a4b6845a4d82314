"""Sample capture on the CAN reader thread: warm-up discard, recording window, counter gaps.

``on_sample`` is called for every SAMPLE frame (up to 5 kHz) and does only list appends and integer
arithmetic. ``time_s`` is the rig's own sample clock: unwrapped ``sample_counter`` / ``sample_rate_hz``, starting
from the counter value of the run's first sample (so its origin is the rig's counter phase, not 0),
which makes a replay of the CAN log give the same times. Each recorded row carries the last measured amplifier voltage
and the last RIG_STATUS damper temperature, set from the engine's poller. ``last_time_s`` is the
``time_s`` of the last sample received (recorded or not): a single float attribute stored on the reader
thread, so another thread reads a whole, current value without taking the lock.

``command(voltage_v)`` (engine thread) marks a stack-voltage command in force; each row carries it as
``voltage_command_v``, and ``command_time_s(seq)`` is the ``time_s`` of the first sample received
after it (``None`` until one arrived): the command's time on the samples' clock, exactly where the
column changes. The monitor's ``stack_voltage_v``, ``stack_current_a`` and ``displacement_setpoint_m``
are taken from each sample (NaN when the monitor is off or its frame was missing).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from pzdrig.rig.records import Sample
from pzdrig.service.storage.segments import SegmentWriter

COUNTER_MODULO = 1 << 16
NAN = float("nan")


@dataclass
class StepWindow:
    """Recording window of one step, in samples after the waveform command."""

    index: int
    discard_samples: int
    record_samples: int
    not_before_s: float                  # host monotonic time of the waveform command
    recorded: int = 0
    discarded: int = 0
    first_time_s: float | None = None    # first recorded sample (after the warm-up), rig clock, s
    last_time_s: float | None = None
    motion_time_s: float | None = None   # first sample received after the waveform command, s
    done: threading.Event = field(default_factory=threading.Event)


@dataclass
class CounterGap:
    after_counter: int
    missing: int
    time_s: float
    host_time_s: float = field(default_factory=time.time)


class Capture:
    """One run's sample path: rig reader thread -> Parquet segments (+ decimated live samples)."""

    def __init__(self, writer: SegmentWriter, sample_rate_hz: float,
                 live: Callable[[dict[str, float]], None] | None = None, live_rate_hz: float = 20.0) -> None:
        self.writer = writer
        self.sample_rate_hz = sample_rate_hz
        self.voltage_v = float("nan")
        self.damper_temperature_c = float("nan")
        self._live = live
        self._live_every = max(1, int(round(sample_rate_hz / live_rate_hz)))
        self._lock = threading.Lock()
        self._window: StepWindow | None = None
        self._counter0: int | None = None
        self._unwrapped = 0
        self._last_counter: int | None = None
        self.gaps: deque[CounterGap] = deque()
        self.samples_seen = 0
        self.samples_recorded = 0
        self.last_sample_host_s: float | None = None
        self.last_time_s: float | None = None  # rig-clock time of the last sample received, s
        self._command: tuple[int, float] = (0, NAN)  # (sequence number, V): one attribute, stored whole
        self._command_seen = 0
        self._command_times: dict[int, float] = {}

    # called on the reader thread ----------------------------------------------------------------
    def on_sample(self, sample: Sample) -> None:
        counter = int(sample.counter)
        if self._last_counter is None:
            self._counter0 = counter
            self._unwrapped = counter  # origin: the rig's counter, the same for live and replay
        else:
            delta = (counter - self._last_counter) % COUNTER_MODULO
            if delta == 0:
                return  # duplicate frame
            if delta != 1:
                self.gaps.append(CounterGap(self._last_counter, delta - 1, self._unwrapped / self.sample_rate_hz))
            self._unwrapped += delta
        self._last_counter = counter
        self.samples_seen += 1
        self.last_sample_host_s = sample.host_time_s
        time_s = self._unwrapped / self.sample_rate_hz
        self.last_time_s = time_s  # one attribute store: other threads read it without the lock
        command_seq, command_v = self._command
        if command_seq != self._command_seen:
            self._command_seen = command_seq
            self._command_times[command_seq] = time_s
        window = self._window
        if window is None or window.done.is_set() or sample.host_time_s < window.not_before_s:
            return
        if window.motion_time_s is None:
            window.motion_time_s = time_s
        if window.discarded < window.discard_samples:
            window.discarded += 1
            return
        self.writer.append((time_s, counter, sample.displacement_m, sample.velocity_m_s, sample.force_n,
                            self.voltage_v, self.damper_temperature_c, window.index,
                            getattr(sample, "stack_voltage_v", NAN), getattr(sample, "stack_current_a", NAN),
                            getattr(sample, "displacement_setpoint_m", NAN), command_v))
        if window.first_time_s is None:
            window.first_time_s = time_s
        window.last_time_s = time_s
        window.recorded += 1
        self.samples_recorded += 1
        if self._live is not None and window.recorded % self._live_every == 0:
            self._live({"time_s": time_s, "displacement_m": sample.displacement_m,
                        "velocity_m_s": sample.velocity_m_s, "force_n": sample.force_n,
                        "voltage_v": self.voltage_v, "voltage_command_v": command_v,
                        "stack_voltage_v": getattr(sample, "stack_voltage_v", NAN), "step": window.index})
        if window.recorded >= window.record_samples:
            window.done.set()

    # called by the engine -----------------------------------------------------------------------
    def begin_step(self, index: int, discard_samples: int, record_samples: int,
                   not_before_s: float | None = None) -> StepWindow:
        window = StepWindow(index, discard_samples, record_samples,
                            time.monotonic() if not_before_s is None else not_before_s)
        self._window = window
        return window

    def command(self, voltage_v: float) -> int:
        """Mark ``voltage_v`` as the setpoint in force from the next sample on; its sequence number."""
        seq = self._command[0] + 1
        self._command = (seq, float(voltage_v))
        return seq

    def command_time_s(self, seq: int) -> float | None:
        """``time_s`` of the first sample received after command ``seq``; None if none arrived yet."""
        return self._command_times.get(seq)

    def end_step(self) -> StepWindow | None:
        window, self._window = self._window, None
        return window

    def take_gaps(self) -> list[CounterGap]:
        gaps = []
        while self.gaps:
            gaps.append(self.gaps.popleft())
        return gaps


class SampleFeed:
    """The rig's sample listener for the engine: the reception time of the latest sample (any run or
    none, for the stale-data check and the rig status) and the current run's ``Capture``, if any."""

    def __init__(self) -> None:
        self.capture: Capture | None = None
        self.last_sample_host_s: float | None = None  # host monotonic time of the latest sample, s

    def on_sample(self, sample: Sample) -> None:
        self.last_sample_host_s = sample.host_time_s
        capture = self.capture
        if capture is not None:
            capture.on_sample(sample)
