"""Streamed and input-pattern steps on the fake rig and fake clock (``fake_rig.py``): the order of the
commands, the input pattern's timing, the recorded window and its new columns, and the safe exits
(hold, abort, stream fault, a refused reference)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pzdrig.service.engine.states import RunState
from pzdrig.service.sequence_limits import POINT_PERIOD_S
from pzdrig.service.sequences import Sequence

from tests.service.fake_rig import SETTLE_S, Bench, FakeRig

RATE_HZ = 500.0
TELEGRAPH = {"kind": "telegraph", "levels_v": [10.0, 140.0], "dwell_s": 0.05, "seed": 3}
RANDOM = {"kind": "random", "rms_mm": 2.0, "band_low_hz": 0.5, "band_high_hz": 8.0, "duration_s": 2.0, "seed": 4,
          "fade_s": 0.2}



def streamed(steps: int = 1, pattern: dict | None = TELEGRAPH, warmup_s: float = 0.5, **extra: object) -> Sequence:
    return Sequence.model_validate({
        "name": "streamed", "sample_rate_hz": RATE_HZ, **extra,
        "steps": [{"voltage_v": 10.0, "warmup_s": warmup_s, "excitation": RANDOM, "input": pattern}
                  for _ in range(steps)]})


def assert_stream_stopped_and_safe(rig: FakeRig, after_s: float) -> None:
    assert rig.names()[-1] == "safe_state", rig.names()[-5:]
    assert rig.stream_stopped_at_s is not None and rig.stream_stopped_at_s >= after_s
    assert [t for t in rig.times_of("stop_setpoints") if t >= after_s], rig.names()[-6:]
    assert rig.voltage_v == 0.0 and not rig.streaming_motion


def test_a_streamed_step_settles_streams_plays_the_pattern_and_records_the_whole_motion(bench: Bench) -> None:
    sequence = streamed()
    run_id = bench.run(sequence)
    assert bench.engine.get(run_id).state is RunState.COMPLETED, bench.engine.get(run_id).reason
    rig, step = bench.rig, sequence.steps[0]
    schedule = step.voltage_schedule()
    points = step.excitation.points(POINT_PERIOD_S)
    assert ("configure_sampling", (RATE_HZ, True)) in [(n, a) for _, n, a in rig.calls]  # 500 Hz: the monitor fits
    names = [n for n in rig.names() if n in ("set_voltage", "wait_voltage_settled", "play_setpoints", "hold")]
    assert names[:3] == ["set_voltage", "wait_voltage_settled", "play_setpoints"]
    assert names[3:-1] == ["set_voltage"] * (len(schedule) - 1) and names[-1] == "hold"
    play_s = rig.times_of("play_setpoints")[0]
    assert play_s - rig.times_of("set_voltage")[0] >= SETTLE_S - 1e-9
    assert [a for _, n, a in rig.calls if n == "play_setpoints"] == [(len(points), POINT_PERIOD_S)]
    # every later command left at its schedule time from the play command (the fake clock wakes exactly)
    sent = [(t - play_s, a[0]) for t, n, a in rig.calls if n == "set_voltage"][1:]
    assert [v for _, v in sent] == [v for _, v in schedule[1:]]
    np.testing.assert_allclose([t for t, _ in sent], [t for t, _ in schedule[1:]], atol=1e-6)
    # the hold only once the rig played the last point
    assert rig.times_of("hold")[0] >= rig.stream_start_s + (len(points) - 1) * POINT_PERIOD_S
    doc = bench.documents(run_id)["steps"][0]
    assert doc["motion"] == step.excitation.model_dump(mode="json") and doc["input"] == {**TELEGRAPH, "random": False}
    assert doc["stream_state"] == "DONE" and doc["input_timing"]["commands_skipped"] == 0
    assert doc["discarded_samples"] == 0.5 * RATE_HZ
    table = bench.samples(run_id).to_pandas()
    assert len(table) == doc["samples"] >= (2.0 - 0.5) * RATE_HZ
    assert table["displacement_setpoint_m"].notna().all() and table["stack_voltage_v"].notna().all()
    # the recorded motion is the reference from warmup_s on (the fake follows it exactly)
    x = table["displacement_m"].to_numpy()
    k = np.round((table["time_s"].to_numpy() - table["time_s"].iloc[0]) * RATE_HZ).astype(int)
    errors = [np.abs(x - points[np.minimum(start + 2 * k, len(points) - 1)]).max() for start in range(1000)]
    start = int(np.argmin(errors))
    assert errors[start] == 0.0 and abs(start * POINT_PERIOD_S - (0.5 - rig.stream_fill_s)) <= 2 / RATE_HZ, start
    # voltage_command_v changes exactly at each command's time_s, the first sample after it was sent
    commands = doc["voltage_commands"]
    assert [c["voltage_v"] for c in commands] == [v for _, v in schedule]
    times = np.array([c["time_s"] for c in commands])
    in_force = np.array([c["voltage_v"] for c in commands])[np.searchsorted(times, table["time_s"], side="right") - 1]
    np.testing.assert_array_equal(table["voltage_command_v"].to_numpy(), in_force)
    np.testing.assert_array_equal(table["stack_voltage_v"].to_numpy(), in_force)  # the fake amplifier is ideal
    row = bench.db.steps(run_id)[0]
    assert row["state"] == "completed" and row["amplitude_mm"] == pytest.approx(np.abs(points).max() * 1e3)


def test_a_sine_step_with_an_input_pattern_plays_it_from_the_sine_command(bench: Bench) -> None:
    sequence = Sequence.model_validate({"name": "sine+steps", "sample_rate_hz": RATE_HZ, "steps": [{
        "voltage_v": 20.0, "warmup_cycles": 1, "cycles": 2, "excitation": {"frequency_hz": 2.0, "amplitude_mm": 5.0},
        "input": {"kind": "steps", "times_s": [0.25, 0.8, 1.2], "voltages_v": [100.0, 0.0, 150.0]}}]})
    run_id = bench.run(sequence)
    assert bench.engine.get(run_id).state is RunState.COMPLETED, bench.engine.get(run_id).reason
    rig = bench.rig
    sine_s = rig.times_of("start_sine")[0]
    sent = [(t - sine_s, a[0]) for t, n, a in rig.calls if n == "set_voltage"]
    assert sent[0][1] == 20.0 and [v for _, v in sent[1:]] == [100.0, 0.0, 150.0]
    np.testing.assert_allclose([t for t, _ in sent[1:]], [0.25, 0.8, 1.2], atol=1e-5)  # the fake clock: exact
    doc = bench.documents(run_id)["steps"][0]
    assert [c["voltage_v"] for c in doc["voltage_commands"]] == [20.0, 100.0, 0.0, 150.0]
    assert doc["motion"]["kind"] == "sine" and doc["input"]["kind"] == "steps"
    table = bench.samples(run_id).to_pandas()  # recorded from 0.5 s (one warm-up cycle) on
    assert set(table["voltage_command_v"]) == {100.0, 0.0, 150.0}


def test_a_hold_mid_stream_stops_streaming_and_repeats_the_step(bench: Bench) -> None:
    engine, rig = bench.engine, bench.rig
    run_id = bench.submit(streamed())
    rig.after_play(1, 1.0, lambda: engine.hold(run_id))
    rig.after_play(1, 2.0, lambda: engine.resume(run_id))
    engine.run_next()
    assert engine.get(run_id).state is RunState.COMPLETED, engine.get(run_id).reason
    hold_s = rig.times_of("play_setpoints")[0] + 1.0
    assert rig.times_of("stop_setpoints")[0] == pytest.approx(hold_s, abs=0.03)  # at the next wake
    assert rig.plays == 2 and [r["state"] for r in bench.db.steps(run_id)] == ["completed"]
    assert sorted((bench.runs_dir / run_id / "discarded").glob("segment-*.parquet"))
    assert len(bench.documents(run_id)["steps"]) == 1


def test_an_abort_mid_stream_stops_streaming_and_leaves_the_rig_safe(bench: Bench) -> None:
    engine, rig = bench.engine, bench.rig
    run_id = bench.submit(streamed())
    rig.after_play(1, 0.7, lambda: engine.abort(run_id, "leak"))
    engine.run_next()
    run = engine.get(run_id)
    assert run.state is RunState.ABORTED and run.reason == "leak"
    abort_s = rig.times_of("play_setpoints")[0] + 0.7
    assert_stream_stopped_and_safe(rig, abort_s)
    assert rig.times_of("safe_state")[-1] - abort_s <= 0.03
    assert bench.documents(run_id)["steps"] == []


def test_a_stream_fault_fails_the_run_naming_the_step_and_leaves_the_rig_safe(bench: Bench) -> None:
    rig = bench.rig
    rig.stream_fault_at_s = bench.clock.now + 1.0  # after the settling: mid-stream
    run_id = bench.run(streamed())
    run = bench.engine.get(run_id)
    assert run.state is RunState.FAILED
    assert run.reason.startswith("steps[0]: setpoint stream FAULT after "), run.reason
    assert_stream_stopped_and_safe(rig, rig.stream_fault_at_s)


def test_a_reference_the_rig_refuses_fails_the_run_before_any_motion(bench: Bench) -> None:
    rig = bench.rig
    rig.play_error = ValueError("displacement_m point 10 = 60.00 mm exceeds stroke_limit_m = ±50.00 mm")
    run_id = bench.run(streamed())
    run = bench.engine.get(run_id)
    assert run.state is RunState.FAILED
    assert run.reason == ("steps[0].excitation: the rig refused the reference: displacement_m point 10 = 60.00 mm "
                          "exceeds stroke_limit_m = ±50.00 mm")
    assert rig.stream is None and rig.names()[-1] == "safe_state" and rig.voltage_v == 0.0
    assert "stop_setpoints" in rig.names()


def test_the_monitor_is_off_when_asked_and_its_columns_are_nan(bench: Bench) -> None:
    run_id = bench.run(streamed(pattern=None, monitor=False))
    assert bench.engine.get(run_id).state is RunState.COMPLETED
    assert ("configure_sampling", (RATE_HZ, False)) in [(n, a) for _, n, a in bench.rig.calls]
    table = bench.samples(run_id).to_pandas()
    assert table["stack_voltage_v"].isna().all() and table["displacement_setpoint_m"].isna().all()
    assert (table["voltage_command_v"] == 10.0).all()  # the constant input: the step's voltage
    doc = bench.documents(run_id)["steps"][0]
    assert doc["voltage_commands"] == [{"time_s": doc["voltage_commands"][0]["time_s"], "voltage_v": 10.0}]
    assert "input" not in doc
    live = [data for event, data in bench.hub.events if event == "sample"]
    assert live and all(d["stack_voltage_v"] is None and d["voltage_command_v"] == 10.0 for d in live)
    json.dumps(live, allow_nan=False)  # strict JSON for the browser: no NaN
