"""Step logic of the run engine on a fake rig and a fake clock: each checkpoint, in milliseconds.

``FakeRig`` implements ``service.engine.ports.RigPort``: it streams SAMPLE records at the sequence's
rate on the fake clock while sampling is on, runs the commanded number of sine cycles, and logs every
call with its (fake) time. ``FakeClock`` implements ``Clock``: ``wait``/``sleep`` advance the simulated
time, delivering the rig's samples and the test's scheduled actions in time order (a wait returns as
soon as its event is set). The engine, its executor, procedures and recorder are the real ones, on a
real SQLite database, real Parquet segments, a real CAN log file and a real run.json (on a RAM disk);
``RunEngine.run_next`` runs a submitted run on the test's thread.
"""

from __future__ import annotations

import heapq
import itertools
import json
import math
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import pyarrow.parquet as pq
import pytest

from rig.config import RigLimits
from rig.records import Fault, RigStatus, Sample
from service.api.routes_runs import run_view
from service.engine.engine import RunEngine
from service.engine.live import LiveHub
from service.engine.states import InvalidTransition, RunRequest, RunState, check_request
from service.sequences import Sequence
from service.storage.db import Database

WALL0_S = 1.7e9          # the fake wall clock = WALL0_S + the fake monotonic clock
MIN_ADVANCE_S = 1e-6     # a wait or sleep of 0 s still lets time go on, as a real clock does
SETTLE_S = 0.05          # the fake amplifier settles in this time, s
RATE_HZ = 100.0
FREQUENCY_HZ = 2.0
WARMUP_CYCLES, CYCLES = 1, 2
DISCARD = int(WARMUP_CYCLES * RATE_HZ / FREQUENCY_HZ)   # 50 samples
RECORD = int(CYCLES * RATE_HZ / FREQUENCY_HZ)           # 100 samples
TERMINAL = {"completed", "aborted", "failed", "interrupted"}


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

    # test helpers -------------------------------------------------------------------------------
    def after_sine(self, number: int, delay_s: float, action: Callable[[], None]) -> None:
        """Run ``action`` ``delay_s`` after the ``number``-th sine command (1-based)."""
        self._after_sine.setdefault(number, []).append((delay_s, action))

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

    def fire(self, now_s: float) -> None:
        self.counter = (self.counter + 1) % 65536
        phase = 2 * math.pi * FREQUENCY_HZ * now_s
        sample = Sample(self.counter, now_s, 0.01 * math.sin(phase) if self.moving else 0.0,
                        0.1 * math.cos(phase) if self.moving else 0.0, 100.0 * self.voltage_v)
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

    def configure_sampling(self, sample_rate_hz: float) -> None:
        self._log("configure_sampling", sample_rate_hz)
        self.rate_hz = sample_rate_hz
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

    def hold(self) -> None:
        self._log("hold")
        self.moving_until_s = None

    def estop(self, reason: str) -> None:
        self._log("estop", reason)
        self.moving_until_s, self.voltage_v = None, 0.0

    def safe_state(self, reason: str) -> None:
        self._log("safe_state", reason)
        self.moving_until_s, self.voltage_v = None, 0.0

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

    def samples(self, run_id: str):
        return pq.read_table(self.runs_dir / run_id / "samples")

    def close(self) -> None:
        self.engine.shutdown()
        self.db.close()


@pytest.fixture
def bench(tmp_path: Path):
    """On a RAM disk where there is one (real files, but an fsync costs nothing), else under tmp_path."""
    shm = Path("/dev/shm")
    with tempfile.TemporaryDirectory(dir=shm if shm.is_dir() else tmp_path) as root:
        bench = Bench(Path(root))
        yield bench
        bench.close()


def sequence(steps: int = 2, temperature_window: dict | None = None, voltage_switch: dict | None = None) -> Sequence:
    return Sequence.model_validate({
        "name": "fake", "damper_id": "pzd-fake", "sample_rate_hz": RATE_HZ, "temperature_window": temperature_window,
        "steps": [{"voltage_v": 30.0 * (i + 1), "warmup_cycles": WARMUP_CYCLES, "cycles": CYCLES,
                   "excitation": {"kind": "sine", "frequency_hz": FREQUENCY_HZ, "amplitude_mm": 10.0},
                   "voltage_switch": voltage_switch} for i in range(steps)]})


def assert_safe_after(rig: FakeRig, time_s: float) -> None:
    """The last command is the safe state, sent at or after ``time_s``; the actuator stopped, 0 V."""
    assert rig.names()[-1] == "safe_state", rig.names()[-5:]
    assert rig.times_of("safe_state")[-1] >= time_s
    assert not rig.moving and rig.voltage_v == 0.0


# set input, settle, move, record, finish ------------------------------------------------------------
def test_each_step_sets_the_voltage_lets_it_settle_then_moves_and_records_exactly(bench: Bench) -> None:
    run_id = bench.run(sequence(steps=2))
    assert bench.engine.get(run_id).state is RunState.COMPLETED, bench.engine.get(run_id).reason
    rig = bench.rig
    commands = [(name, args) for _, name, args in rig.calls if name in ("set_voltage", "wait_voltage_settled",
                                                                        "start_sine", "hold")]
    names = [name for name, _ in commands]
    assert names[:3] == ["set_voltage", "wait_voltage_settled", "start_sine"]
    first_hold = names.index("hold")
    assert names[first_hold + 1: first_hold + 4] == ["set_voltage", "wait_voltage_settled", "start_sine"]
    assert [args[0] for name, args in commands if name == "set_voltage"] == [30.0, 60.0]
    # warm-up + recorded + one run-out cycle commanded; 10 mm, 2 Hz
    assert commands[2][1] == pytest.approx((0.01, FREQUENCY_HZ, 0.0, WARMUP_CYCLES + CYCLES + 1))
    # the sine only after the settling time; the rig finished the run-out cycle before the next step
    sines = rig.times_of("start_sine")
    assert sines[0] - rig.times_of("set_voltage")[0] >= SETTLE_S - 1e-9
    assert sines[1] - sines[0] >= (WARMUP_CYCLES + CYCLES + 1) / FREQUENCY_HZ
    docs = bench.documents(run_id)
    assert [s["index"] for s in docs["steps"]] == [0, 1]
    for step, voltage_v in zip(docs["steps"], (30.0, 60.0), strict=True):
        assert step["samples"] == RECORD and step["discarded_samples"] == DISCARD
        assert step["voltage_measured_v"] == pytest.approx(voltage_v + 0.1)
        assert step["damper_temperature_start_c"] == 35.0 and "voltage_commands" not in step
    assert docs["stop"]["exit_status"] == "completed" and docs["stop"]["num_samples"] == 2 * RECORD
    table = bench.samples(run_id)
    assert table.num_rows == 2 * RECORD == bench.row(run_id)["samples"]
    assert table.column("step").to_pylist() == [0] * RECORD + [1] * RECORD
    assert [row["state"] for row in bench.db.steps(run_id)] == ["completed", "completed"]
    assert bench.row(run_id)["state"] == "completed" and bench.row(run_id)["progress"] == pytest.approx(1.0)
    assert bench.hub.states(run_id) == ["queued", "arming", "running", "completed"]
    assert_safe_after(rig, sines[-1])


def test_a_voltage_that_does_not_settle_fails_the_run_before_any_motion(bench: Bench) -> None:
    bench.rig.settle_error = TimeoutError("measured 3.0 V, setpoint 30.0 V after 5.0 s")
    run_id = bench.run(sequence(steps=1))
    run = bench.engine.get(run_id)
    assert run.state is RunState.FAILED
    assert run.reason == "steps[0].voltage_v=30.0 V: amplifier did not settle: measured 3.0 V, setpoint 30.0 V after 5.0 s"
    assert bench.row(run_id)["reason"] == run.reason and "start_sine" not in bench.rig.names()
    assert_safe_after(bench.rig, bench.rig.times_of("wait_voltage_settled")[0] + 5.0)


def test_the_step_waits_for_the_temperature_window_then_moves(bench: Bench) -> None:
    start_s = bench.clock.now
    bench.rig.temperature_c = lambda now_s: 20.0 if now_s < start_s + 3.0 else 35.0
    run_id = bench.run(sequence(steps=1, temperature_window={"min_c": 30, "max_c": 45, "timeout_s": 10}))
    assert bench.engine.get(run_id).state is RunState.COMPLETED
    assert bench.rig.times_of("start_sine")[0] >= start_s + 3.0
    waits = [data for event, data in bench.hub.events if event == "progress" and data.get("waiting")]
    assert waits and all(w["waiting"] == "temperature" and w["damper_temperature_c"] == 20.0 for w in waits)
    assert bench.documents(run_id)["steps"][0]["damper_temperature_start_c"] == 35.0


def test_a_temperature_outside_the_window_past_its_timeout_fails_the_run(bench: Bench) -> None:
    bench.rig.temperature_c = lambda now_s: 20.0
    start_s = bench.clock.now
    run_id = bench.run(sequence(steps=1, temperature_window={"min_c": 30, "max_c": 45, "timeout_s": 2}))
    run = bench.engine.get(run_id)
    assert run.state is RunState.FAILED
    assert run.reason == "steps[0]: damper temperature 20.0 degC not inside [30.0, 45.0] degC within timeout_s=2.0"
    assert bench.clock.now - start_s >= 2.0 and "start_sine" not in bench.rig.names()
    assert_safe_after(bench.rig, start_s + 2.0)


def test_samples_that_stop_coming_fail_the_run_naming_the_step(bench: Bench) -> None:
    bench.rig.stop_streaming_at_sine = 2  # the second step's sine: no SAMPLE frame from then on
    run_id = bench.run(sequence(steps=2))
    run = bench.engine.get(run_id)
    assert run.state is RunState.FAILED and run.reason == "steps[1]: no SAMPLE frame for more than 1.0 s"
    sine_s = bench.rig.times_of("start_sine")[1]
    assert_safe_after(bench.rig, sine_s + 1.0)
    assert [s["index"] for s in bench.documents(run_id)["steps"]] == [0]  # the failed step has no document
    assert bench.documents(run_id)["stop"]["exit_status"] == "failed"


# pause, hold, resume, abort, faults --------------------------------------------------------------
def test_a_pause_takes_effect_at_the_step_boundary_and_resume_starts_the_next_step(bench: Bench) -> None:
    engine, rig = bench.engine, bench.rig
    resumed_at: list[float] = []

    def resume() -> None:
        resumed_at.append(bench.clock.now)
        engine.resume(run_id)

    run_id = bench.submit(sequence(steps=2))
    rig.after_sine(1, 0.8, lambda: engine.pause(run_id))   # mid-record of step 0
    rig.after_sine(1, 6.0, resume)                          # well after step 0 ended
    engine.run_next()
    assert engine.get(run_id).state is RunState.COMPLETED
    assert bench.hub.states(run_id) == ["queued", "arming", "running", "paused", "running", "completed"]
    assert [s["samples"] for s in bench.documents(run_id)["steps"]] == [RECORD, RECORD]  # step 0 ran to its end
    assert rig.sines == 2 and rig.times_of("start_sine")[1] >= resumed_at[0]
    paused_s = rig.times_of("start_sine")[0] + (WARMUP_CYCLES + CYCLES + 1) / FREQUENCY_HZ
    assert any(paused_s <= t < resumed_at[0] for t in rig.times_of("hold"))  # the actuator held while paused


def test_a_resume_before_the_step_boundary_cancels_the_pause(bench: Bench) -> None:
    engine = bench.engine
    run_id = bench.submit(sequence(steps=2))
    bench.rig.after_sine(1, 0.5, lambda: engine.pause(run_id))
    bench.rig.after_sine(1, 0.7, lambda: engine.resume(run_id))
    engine.run_next()
    assert bench.hub.states(run_id) == ["queued", "arming", "running", "completed"]


def test_a_hold_stops_the_actuator_at_once_and_repeats_the_step_on_resume(bench: Bench) -> None:
    engine, rig = bench.engine, bench.rig
    run_id = bench.submit(sequence(steps=2))
    rig.after_sine(1, 1.2, lambda: engine.hold(run_id))    # after the warm-up: samples were recorded
    rig.after_sine(1, 3.0, lambda: engine.resume(run_id))
    engine.run_next()
    assert engine.get(run_id).state is RunState.COMPLETED
    hold_s = rig.times_of("start_sine")[0] + 1.2
    assert hold_s in rig.times_of("hold")  # from the request, at once
    assert rig.sines == 3  # step 0 twice, step 1 once
    assert bench.hub.states(run_id) == ["queued", "arming", "running", "paused", "running", "completed"]
    directory = bench.runs_dir / run_id
    held = sorted((directory / "discarded").glob("segment-*.parquet"))
    assert held and sum(pq.read_table(p).num_rows for p in held) > 0  # the held attempt's samples, set apart
    table = bench.samples(run_id)
    assert table.column("step").to_pylist() == [0] * RECORD + [1] * RECORD  # only the completed attempts
    assert [row["state"] for row in bench.db.steps(run_id)] == ["completed", "completed"]


def test_an_abort_while_moving_leaves_the_rig_safe(bench: Bench) -> None:
    engine, rig = bench.engine, bench.rig
    run_id = bench.submit(sequence(steps=2))
    rig.after_sine(1, 0.9, lambda: engine.abort(run_id, "leak"))
    engine.run_next()
    run = engine.get(run_id)
    assert run.state is RunState.ABORTED and run.reason == "leak" and bench.row(run_id)["state"] == "aborted"
    assert rig.sines == 1
    abort_s = rig.times_of("start_sine")[0] + 0.9
    assert_safe_after(rig, abort_s)
    assert rig.times_of("safe_state")[-1] - abort_s <= 0.05  # at the record wait's next wake (20 ms)
    docs = bench.documents(run_id)
    assert docs["steps"] == [] and docs["stop"]["exit_status"] == "aborted" and docs["stop"]["reason"] == "leak"
    with pytest.raises(InvalidTransition, match="run is aborted"):
        engine.resume(run_id)


def test_a_rig_fault_while_recording_fails_the_run_and_leaves_the_rig_safe(bench: Bench) -> None:
    engine, rig = bench.engine, bench.rig
    run_id = bench.submit(sequence(steps=2))
    rig.after_sine(1, 1.0, lambda: rig.inject_fault("FORCE_LIMIT", "force 21000 N beyond 20000 N"))
    engine.run_next()
    run = engine.get(run_id)
    assert run.state is RunState.FAILED and run.reason == "rig fault FORCE_LIMIT: force 21000 N beyond 20000 N"
    assert_safe_after(rig, rig.times_of("start_sine")[0] + 1.0)
    docs = bench.documents(run_id)
    assert [f["code"] for f in docs["faults"]] == ["FORCE_LIMIT"] and docs["stop"]["exit_status"] == "failed"
    assert bench.row(run_id)["state"] == "failed" and bench.row(run_id)["reason"] == run.reason


def test_requests_are_checked_against_the_request_table() -> None:
    assert check_request(RunState.RUNNING, RunRequest.PAUSE) is RunState.PAUSED
    assert check_request(RunState.PAUSED, RunRequest.RESUME) is RunState.RUNNING
    assert check_request(RunState.RUNNING, RunRequest.RESUME, pause_pending=True) is RunState.RUNNING
    assert check_request(RunState.QUEUED, RunRequest.ABORT) is RunState.ABORTED
    with pytest.raises(InvalidTransition, match="run is arming; cannot go to paused"):
        check_request(RunState.ARMING, RunRequest.HOLD)
    with pytest.raises(InvalidTransition, match="run is running; cannot go to running"):
        check_request(RunState.RUNNING, RunRequest.RESUME)
    for request in RunRequest:
        with pytest.raises(InvalidTransition, match="run is completed"):
            check_request(RunState.COMPLETED, request)


# voltage switching --------------------------------------------------------------------------------
def test_a_switching_step_alternates_the_setpoint_on_its_schedule(bench: Bench) -> None:
    half_period_s = 0.35  # not a divisor of the step: no switch due at the instant the window fills
    run_id = bench.run(sequence(steps=1, voltage_switch={"voltage_v": 150.0, "half_period_s": half_period_s}))
    assert bench.engine.get(run_id).state is RunState.COMPLETED, bench.engine.get(run_id).reason
    rig = bench.rig
    sine_s = rig.times_of("start_sine")[0]
    switches = [(t, args[0]) for t, name, args in rig.calls if name == "set_voltage" and t > sine_s]
    recorded_until_s = sine_s + (DISCARD + RECORD) / RATE_HZ
    assert len(switches) == int((recorded_until_s - sine_s) / half_period_s)  # each due one, until the window is full
    for k, (time_s, voltage_v) in enumerate(switches, start=1):
        assert time_s == pytest.approx(sine_s + k * half_period_s, abs=1e-3)  # on time (the wait wakes for it)
        assert voltage_v == (150.0 if k % 2 else 30.0)
    step = bench.documents(run_id)["steps"][0]
    assert step["voltage_switch"] == {"voltage_v": 150.0, "half_period_s": half_period_s}
    commands = step["voltage_commands"]
    assert [c["voltage_v"] for c in commands] == [30.0] + [v for _, v in switches]
    times = [c["time_s"] for c in commands]
    assert times[0] < step["first_time_s"] and times == sorted(times)
    assert times[1] - times[0] == pytest.approx(half_period_s, abs=1.5 / RATE_HZ)  # on the samples' clock


# store failures: every resource closed, the truth kept ---------------------------------------------
def segment_threads() -> set[threading.Thread]:
    """The segment writers' flush threads alive now."""
    return {thread for thread in threading.enumerate() if thread.name == "segment-flush" and thread.is_alive()}


def test_a_can_log_that_cannot_be_created_fails_the_run_and_closes_what_was_opened(bench: Bench) -> None:
    before = segment_threads()
    run_id = "run-can-log"
    (bench.runs_dir / run_id / "can.blf").mkdir(parents=True)  # a directory where the CAN log should be
    bench.engine.submit(run_id, sequence(steps=1), "tester")
    bench.engine.run_next()
    run = bench.engine.get(run_id)
    path = bench.runs_dir / run_id / "can.blf"
    assert run.state is RunState.FAILED
    assert run.reason == f"write error writing CAN log {path}: Is a directory"
    assert bench.row(run_id)["state"] == "failed" and bench.row(run_id)["reason"] == run.reason
    assert not segment_threads() - before  # the segment writer that was opened is closed
    assert "enable_hydraulics" not in bench.rig.names() and bench.rig.names()[-1] == "safe_state"
    docs = bench.documents(run_id)
    assert docs["stop"]["exit_status"] == "failed" and docs["stop"]["reason"] == run.reason
    # the next run records normally
    next_id = bench.run(sequence(steps=1))
    assert bench.engine.get(next_id).state is RunState.COMPLETED and not segment_threads() - before


def test_a_database_that_refuses_writes_fails_the_run_and_the_view_tells_the_truth(bench: Bench) -> None:
    before = segment_threads()
    run_id = bench.submit(sequence(steps=2))
    bench.rig.after_sine(1, 1.0, lambda: bench.db.execute("PRAGMA query_only = ON"))  # SQLite refuses writes
    bench.engine.run_next()
    run = bench.engine.get(run_id)
    assert run.state is RunState.FAILED
    assert run.reason == "database write failed: attempt to write a readonly database"
    assert bench.row(run_id)["state"] == "running"  # the row could not record the end ...
    view = run_view(SimpleNamespace(db=bench.db, engine=bench.engine), run_id)
    assert view["state"] == "failed" and view["reason"] == run.reason  # ... the run's view does
    assert_safe_after(bench.rig, bench.rig.times_of("start_sine")[0] + 1.0)
    assert bench.documents(run_id)["stop"]["reason"] == run.reason
    assert not segment_threads() - before
    bench.db.execute("PRAGMA query_only = OFF")
