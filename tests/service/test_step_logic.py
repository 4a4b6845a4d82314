"""Step logic of the run engine on a fake rig and a fake clock (``fake_rig.py``): each checkpoint, in
milliseconds. The engine, its executor, procedures and recorder are the real ones, on a real SQLite
database, real Parquet segments, a real CAN log file and a real run.json (on a RAM disk);
``RunEngine.run_next`` runs a submitted run on the test's thread, the fake clock's waits advance the
simulated time, and the test schedules its requests (pause, hold, abort, a fault) on that time.
"""

from __future__ import annotations

import threading
from types import SimpleNamespace

import pyarrow.parquet as pq
import pytest
from pzdrig.service.api.routes_runs import run_view
from pzdrig.service.engine.states import InvalidTransition, RunRequest, RunState, check_request
from pzdrig.service.sequences import Sequence

from tests.service.fake_rig import SETTLE_S, Bench, FakeRig

RATE_HZ = 100.0
FREQUENCY_HZ = 2.0
WARMUP_CYCLES, CYCLES = 1, 2
DISCARD = int(WARMUP_CYCLES * RATE_HZ / FREQUENCY_HZ)   # 50 samples
RECORD = int(CYCLES * RATE_HZ / FREQUENCY_HZ)           # 100 samples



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



def test_a_missing_monitor_frame_is_recorded_with_the_run_but_does_not_fail_it(bench: Bench) -> None:
    engine, rig = bench.engine, bench.rig
    run_id = bench.submit(sequence(steps=1))
    rig.after_sine(1, 0.5, lambda: rig.inject_fault("MONITOR_GAP", "no SAMPLE_MONITOR frame for sample 1234"))
    engine.run_next()
    run = engine.get(run_id)
    assert run.state is RunState.COMPLETED, run.reason
    docs = bench.documents(run_id)
    assert [f["code"] for f in docs["faults"]] == ["MONITOR_GAP"]
    assert docs["faults"][0]["reason"] == "no SAMPLE_MONITOR frame for sample 1234"
    assert docs["stop"]["exit_status"] == "completed"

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


def test_the_rig_facade_and_the_fake_offer_every_member_of_the_rig_port() -> None:
    from pzdrig.rig.rig import Rig
    from pzdrig.service.engine.ports import RigPort

    members = [name for name in vars(RigPort) if not name.startswith("_")]
    assert {"start_sine", "safe_state", "wait_voltage_settled", "last_measured_voltage_v"} <= set(members)
    for cls in (Rig, FakeRig):
        assert [name for name in members if not hasattr(cls, name)] == [], cls
