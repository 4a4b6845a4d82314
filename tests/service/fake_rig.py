"""A fake rig and a fake clock for the run engine's step-logic tests (``test_step_logic.py``).

``FakeRig`` implements ``service.engine.ports.RigPort``: it streams SAMPLE records at the configured
rate on the fake clock while sampling is on, runs the commanded number of sine cycles, and logs every
call with its (fake) time. ``FakeClock`` implements ``Clock``: ``wait``/``sleep`` advance the simulated
time, delivering the rig's samples and scheduled actions in time order (a wait returns as soon as its
event is set). ``Bench``: the real ``RunEngine`` over both, with a real database and run directories.
"""

from __future__ import annotations

import heapq
import itertools
import json
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from pzdrig.rig.config import RigLimits
from pzdrig.rig.records import Fault, RigStatus, Sample
from pzdrig.service.engine.engine import RunEngine
from pzdrig.service.engine.live import LiveHub
from pzdrig.service.sequences import Sequence
from pzdrig.service.storage.db import Database

WALL0_S = 1.7e9          # the fake wall clock = WALL0_S + the fake monotonic clock
MIN_ADVANCE_S = 1e-6     # a wait or sleep of 0 s still lets time go on, as a real clock does
SETTLE_S = 0.05          # the fake amplifier settles in this time, s
MOTION_FREQUENCY_HZ = 2.0  # the fake displacement's frequency (samples only), Hz


@dataclass(frozen=True, slots=True)
class FakeSample:
    """``rig.records.Sample`` with the monitor's fields (as the contract of issue 12 has them)."""

    counter: int
    host_time_s: float
    displacement_m: float
    velocity_m_s: float
    force_n: float
    stack_voltage_v: float = math.nan
    stack_current_a: float = math.nan
    displacement_setpoint_m: float = math.nan


@dataclass
class FakeProgress:
    """``rig.records.SetpointProgress``."""

    state: str
    points_total: int
    points_sent: int
    points_played: int
    point_period_s: float


class FakeClock:
    """Simulated time; sources (the fake rig) and scheduled actions fire in time order."""

    def __init__(self, start_s: float = 1000.0) -> None:
        self.now = start_s
        self._timers: list[tuple[float, int, Callable[[], None]]] = []
        self._order = itertools.count()
        self.sources: list[FakeRig] = []

    def monotonic(self) -> float:
        return self.now

    def time(self) -> float:
        return WALL0_S + self.now

    def at(self, time_s: float, action: Callable[[], None]) -> None:
        heapq.heappush(self._timers, (time_s, next(self._order), action))

    def sleep(self, duration_s: float) -> None:
        self._advance(self.now + max(duration_s, MIN_ADVANCE_S), None)

    def wait(self, event: threading.Event, timeout_s: float) -> bool:
        if event.is_set():
            return True
        return self._advance(self.now + max(timeout_s, MIN_ADVANCE_S), event)

    def _advance(self, target_s: float, event: threading.Event | None) -> bool:
        while True:
            timer_s = self._timers[0][0] if self._timers else math.inf
            source_s = min((source.next_due_s() for source in self.sources), default=math.inf)
            due_s = min(timer_s, source_s)
            if due_s > target_s:
                self.now = target_s
                return event is not None and event.is_set()
            self.now = max(self.now, due_s)
            if timer_s <= source_s:
                heapq.heappop(self._timers)[2]()
            else:
                for source in self.sources:
                    if source.next_due_s() <= due_s:
                        source.fire(due_s)
            if event is not None and event.is_set():
                return True


class FakeRig:
    """A ``RigPort`` on the fake clock; ``calls`` is every command as (fake time, name, args)."""

    def __init__(self, clock: FakeClock) -> None:
        self.clock = clock
        clock.sources.append(self)
        self.calls: list[tuple[float, str, tuple]] = []
        self.sample_listeners: list[Callable[[Sample], None]] = []
        self.fault_listeners: list[Callable[[Fault], None]] = []
        self.rate_hz: float | None = None
        self.streaming = True                 # False: the SAMPLE frames stop
        self.stop_streaming_at_sine: int | None = None
        self.settle_error: Exception | None = None
        self.temperature_c: Callable[[float], float] = lambda now_s: 35.0
        self.voltage_v = 0.0
        self.moving_until_s: float | None = None  # fake time the commanded cycles end (inf: endless)
        self.counter = 0
        self._next_sample_s = math.inf
        self._after_sine: dict[int, list[tuple[float, Callable[[], None]]]] = {}
        self.sines = 0
        self.monitor = False
        self.stream: np.ndarray | None = None     # the streamed reference, m
        self.stream_start_s = math.nan            # fake time its first point plays
        self.stream_period_s = 1e-3
        self.stream_stopped_at_s: float | None = None
        self.stream_fault_at_s: float | None = None  # fake time the stream reports FAULT (test)
        self.play_error: Exception | None = None
        self.stream_fill_s = 0.01                 # buffer fill before the first point plays, s
        self.plays = 0
        self._after_play: dict[int, list[tuple[float, Callable[[], None]]]] = {}

    # test helpers -------------------------------------------------------------------------------
    def after_sine(self, number: int, delay_s: float, action: Callable[[], None]) -> None:
        """Run ``action`` ``delay_s`` after the ``number``-th sine command (1-based)."""
        self._after_sine.setdefault(number, []).append((delay_s, action))

    def after_play(self, number: int, delay_s: float, action: Callable[[], None]) -> None:
        """Run ``action`` ``delay_s`` after the ``number``-th ``play_setpoints`` (1-based)."""
        self._after_play.setdefault(number, []).append((delay_s, action))

    def inject_fault(self, code: str, reason: str) -> None:
        fault = Fault(code, reason, 1.0, "rig", self.clock.time())
        for listener in self.fault_listeners:
            listener(fault)

    def times_of(self, name: str) -> list[float]:
        return [time_s for time_s, call, _ in self.calls if call == name]

    def names(self) -> list[str]:
        return [call for _, call, _ in self.calls]

    @property
    def moving(self) -> bool:
        return self.moving_until_s is not None and self.clock.now < self.moving_until_s

    # clock source -------------------------------------------------------------------------------
    def next_due_s(self) -> float:
        return self._next_sample_s if self.streaming and self.rate_hz else math.inf

    def setpoint_at(self, now_s: float) -> float | None:
        """The streamed reference at ``now_s`` (held at the last point after it), m; None if not streaming."""
        if self.stream is None:
            return None
        end_s = self.stream_stopped_at_s if self.stream_stopped_at_s is not None else math.inf
        k = int(round((min(now_s, end_s) - self.stream_start_s) / self.stream_period_s))
        return float(self.stream[min(max(k, 0), len(self.stream) - 1)])

    def fire(self, now_s: float) -> None:
        self.counter = (self.counter + 1) % 65536
        phase = 2 * math.pi * MOTION_FREQUENCY_HZ * now_s
        setpoint = self.setpoint_at(now_s)
        if setpoint is not None:
            x, v = setpoint, 0.0
        else:
            x, v = (0.01 * math.sin(phase), 0.1 * math.cos(phase)) if self.moving else (0.0, 0.0)
        monitor = (self.voltage_v, 0.001, x) if self.monitor else (math.nan, math.nan, math.nan)
        sample = FakeSample(self.counter, now_s, x, v, 100.0 * self.voltage_v, *monitor)
        self._next_sample_s = now_s + 1.0 / self.rate_hz
        for listener in self.sample_listeners:
            listener(sample)

    # RigPort ------------------------------------------------------------------------------------
    def _log(self, name: str, *args: object) -> None:
        self.calls.append((self.clock.now, name, args))

    def add_sample_listener(self, cb: Callable[[Sample], None]) -> None:
        self.sample_listeners.append(cb)

    def add_fault_listener(self, cb: Callable[[Fault], None]) -> None:
        self.fault_listeners.append(cb)

    def add_frame_listener(self, listener: object) -> None:
        self._log("add_frame_listener")

    def flush_frame_listeners(self, timeout_s: float = 1.0) -> bool:
        return True

    def enable_hydraulics(self) -> None:
        self._log("enable_hydraulics")

    def configure_sampling(self, sample_rate_hz: float, monitor: bool = True) -> None:
        self._log("configure_sampling", sample_rate_hz, monitor)
        self.rate_hz = sample_rate_hz
        self.monitor = monitor
        self._next_sample_s = self.clock.now + 1.0 / sample_rate_hz

    def set_voltage(self, voltage_v: float) -> None:
        self._log("set_voltage", voltage_v)
        self.voltage_v = voltage_v

    def wait_voltage_settled(self, tolerance_v: float = 0.5, timeout_s: float = 5.0) -> float:
        self._log("wait_voltage_settled", timeout_s)
        if self.settle_error is not None:
            self.clock.sleep(timeout_s)
            raise self.settle_error
        self.clock.sleep(SETTLE_S)
        return self.voltage_v + 0.1

    @property
    def last_measured_voltage_v(self) -> float:
        return self.voltage_v

    def start_sine(self, amplitude_m: float, frequency_hz: float, offset_m: float = 0.0, cycles: int = 0) -> None:
        self._log("start_sine", amplitude_m, frequency_hz, offset_m, cycles)
        self.sines += 1
        self.moving_until_s = self.clock.now + cycles / frequency_hz if cycles else math.inf
        if self.stop_streaming_at_sine == self.sines:
            self.streaming = False
        for delay_s, action in self._after_sine.get(self.sines, []):
            self.clock.at(self.clock.now + delay_s, action)

    def play_setpoints(self, displacement_m: np.ndarray, point_period_s: float) -> None:
        self._log("play_setpoints", len(displacement_m), point_period_s)
        if self.play_error is not None:
            raise self.play_error
        self.stream = np.asarray(displacement_m, dtype=float)
        self.stream_period_s = point_period_s
        self.stream_start_s = self.clock.now + self.stream_fill_s
        self.stream_stopped_at_s = None
        self.plays += 1
        for delay_s, action in self._after_play.get(self.plays, []):
            self.clock.at(self.clock.now + delay_s, action)

    def setpoint_progress(self) -> FakeProgress:
        total = 0 if self.stream is None else len(self.stream)
        if self.stream is None:
            return FakeProgress("IDLE", 0, 0, 0, self.stream_period_s)
        now = self.clock.now if self.stream_stopped_at_s is None else self.stream_stopped_at_s
        played = min(total, max(0, int((now - self.stream_start_s) / self.stream_period_s) + 1))
        if self.stream_fault_at_s is not None and self.clock.now >= self.stream_fault_at_s:
            state = "FAULT"
        elif played >= total:
            state = "DONE"
        elif self.stream_stopped_at_s is not None:
            state = "IDLE"
        else:
            state = "PLAYING" if played > 0 else "FILLING"
        return FakeProgress(state, total, total, played, self.stream_period_s)

    def stop_setpoints(self) -> None:
        self._log("stop_setpoints")
        if self.stream is not None and self.stream_stopped_at_s is None:
            self.stream_stopped_at_s = self.clock.now

    @property
    def streaming_motion(self) -> bool:
        """The reference still plays (started, not stopped, not past its last point)."""
        return self.stream is not None and self.setpoint_progress().state in ("FILLING", "PLAYING")

    def hold(self) -> None:
        self._log("hold")
        self.moving_until_s = None
        if self.stream is not None and self.stream_stopped_at_s is None:
            self.stream_stopped_at_s = self.clock.now

    def estop(self, reason: str) -> None:
        self._log("estop", reason)
        self.moving_until_s, self.voltage_v = None, 0.0
        self.stop_setpoints()

    def safe_state(self, reason: str) -> None:
        self._log("safe_state", reason)
        self.moving_until_s, self.voltage_v = None, 0.0
        if self.stream is not None and self.stream_stopped_at_s is None:
            self.stream_stopped_at_s = self.clock.now

    def status(self) -> RigStatus:
        return RigStatus("RUNNING" if self.moving else "ENABLED_HOLD", 0, 0, 2e7,
                         self.temperature_c(self.clock.now), 0.0)

    def reset_faults(self) -> None:
        self._log("reset_faults")

    @property
    def limits(self) -> RigLimits:
        return RigLimits()

    def config_snapshot(self) -> dict[str, object]:
        return {"rig": "fake"}


class RecordingHub(LiveHub):
    """The live hub, keeping every published event."""

    def __init__(self) -> None:
        super().__init__()
        self.events: list[tuple[str, dict]] = []

    def publish(self, event: str, data: dict) -> None:
        self.events.append((event, data))
        super().publish(event, data)

    def states(self, run_id: str) -> list[str]:
        return [data["state"] for event, data in self.events if event == "state" and data["run_id"] == run_id]


class Bench:
    """A real engine over a fake rig and clock, its database and run directories under ``root``."""

    def __init__(self, root: Path) -> None:
        self.clock = FakeClock()
        self.rig = FakeRig(self.clock)
        self.db = Database(root / "pzdrig.sqlite")
        self.runs_dir = root / "runs"
        self.hub = RecordingHub()
        self.engine = RunEngine(self.rig, self.db, self.runs_dir, self.hub, lambda: {"pzdrig_version": "test"},
                                flush_period_s=0.25, clock=self.clock)
        self.engine.attach()
        self._ids = itertools.count()

    def submit(self, sequence: Sequence) -> str:
        run_id = f"run-{next(self._ids)}"
        self.engine.submit(run_id, sequence, "tester")
        return run_id

    def run(self, sequence: Sequence) -> str:
        run_id = self.submit(sequence)
        assert self.engine.run_next() is self.engine.get(run_id)
        assert self.engine.get(run_id).machine.terminal
        return run_id

    def row(self, run_id: str) -> dict:
        return self.db.get_run(run_id)

    def documents(self, run_id: str) -> dict:
        return json.loads((self.runs_dir / run_id / "run.json").read_text())

    def samples(self, run_id: str) -> pa.Table:
        return pq.read_table(self.runs_dir / run_id / "samples")

    def close(self) -> None:
        self.engine.shutdown()
        self.db.close()
