"""A step that switches the stack voltage while the actuator runs (input-lag tests): the schedule,
the run.json ``voltage_commands`` on the samples' clock, the damping they cause, 422s and a safe abort,
on the in-process simulated rig through the real engine."""

from __future__ import annotations

import io
import json
import math
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from pzdrig.service.engine.voltage_switch import VoltageSchedule

from tests.service.conftest import TERMINAL, short_sequence

RATE_HZ = 500.0
FREQUENCY_HZ = 2.0
HALF_PERIOD_S = 0.5  # one motion cycle at each voltage
LOW_V, HIGH_V = 0.0, 120.0
# A command is sent on the first loop wake at or after its due time: the loop sleeps at most 20 ms
# (LOOP_PERIOD_S) and wakes early for a due switch, so its lateness is thread-scheduling jitter,
# < 20 ms even on a loaded 2-core machine. Its time_s is the last sample received: quantised to
# 1/RATE_HZ, plus the jitter of the CAN delivery (a few ms). So two commands' spacing deviates from
# half_period_s by at most 20 ms + 2 sample periods + 10 ms of delivery jitter.
SPACING_TOLERANCE_S = 0.020 + 2 / RATE_HZ + 0.010


def switching_sequence(cycles: int = 4, half_period_s: float = HALF_PERIOD_S, plain_step_v: float | None = 60.0) -> dict:
    """Step 0 alternates LOW_V <-> HIGH_V; an optional plain step 1 follows (its own voltage, no switch)."""
    sequence = short_sequence(steps=1, frequency_hz=FREQUENCY_HZ, cycles=cycles, warmup_cycles=1,
                              sample_rate_hz=RATE_HZ, first_voltage_v=LOW_V)
    sequence["steps"][0]["voltage_switch"] = {"voltage_v": HIGH_V, "half_period_s": half_period_s}
    if plain_step_v is not None:
        plain = short_sequence(steps=1, frequency_hz=FREQUENCY_HZ, sample_rate_hz=RATE_HZ,
                               first_voltage_v=plain_step_v)["steps"][0]
        sequence["steps"].append(plain)
    return sequence


def start(api, sequence: dict) -> str:
    response = api.post("/runs", json={"sequence": sequence})
    assert response.status_code == 202, response.text
    return response.json()["id"]


# the schedule on its own -------------------------------------------------------------------------
def test_schedule_alternates_drift_free_and_sends_only_the_latest_late_setpoint() -> None:
    schedule = VoltageSchedule(10.0, 100.0, 0.5, start_s=1000.0)
    assert schedule.due(1000.49) is None and schedule.seconds_to_next(1000.49) == pytest.approx(0.01)
    assert schedule.due(1000.51) == 100.0 and schedule.due(1000.52) is None
    assert schedule.seconds_to_next(1000.52) == pytest.approx(0.48)  # due at start + 2 * half, not 0.5 after 1000.51
    assert schedule.due(1001.0) == 10.0
    assert schedule.due(1002.6) == 100.0 and schedule.index == 5  # late: setpoints 3 and 4 are skipped
    schedule.record(10.0, 3.25)
    assert schedule.commands == [{"time_s": 3.25, "voltage_v": 10.0}]


# a completed switching run -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def switching_run(sim_api) -> dict:
    sim_api.settle_idle()
    run_id = start(sim_api, switching_sequence())
    view = sim_api.wait_state(run_id, TERMINAL, 60)
    assert view["state"] == "completed", (view["reason"], view)
    docs = sim_api.get(f"/runs/{run_id}/documents").json()
    samples = pd.read_csv(io.StringIO(sim_api.get(f"/runs/{run_id}/data.csv").text))
    return {"id": run_id, "docs": docs, "samples": samples}


def test_voltage_commands_alternate_on_the_sample_clock(switching_run: dict) -> None:
    step, plain = switching_run["docs"]["steps"]
    assert step["voltage_switch"] == {"voltage_v": HIGH_V, "half_period_s": HALF_PERIOD_S}
    commands = step["voltage_commands"]
    voltages = [c["voltage_v"] for c in commands]
    assert voltages == [LOW_V if k % 2 == 0 else HIGH_V for k in range(len(commands))]
    duration_s = (step["warmup_cycles"] + step["cycles"]) / FREQUENCY_HZ
    assert abs(len(commands) - duration_s / HALF_PERIOD_S) <= 1, commands
    times = np.array([c["time_s"] for c in commands])
    spacing = np.diff(times)
    assert np.all(np.abs(spacing - HALF_PERIOD_S) <= SPACING_TOLERANCE_S), spacing
    # the first command is the step's first sample after the sine command: the warm-up follows it
    assert step["first_time_s"] == pytest.approx(times[0] + step["discarded_samples"] / RATE_HZ, abs=1.5 / RATE_HZ)
    assert np.all(times[1:] <= step["last_time_s"]), (times, step["last_time_s"])
    samples = switching_run["samples"]
    own = samples[samples["step"] == 0]["time_s"]
    assert own.min() == pytest.approx(step["first_time_s"]) and own.max() == pytest.approx(step["last_time_s"])
    assert "voltage_commands" not in plain and "voltage_switch" not in plain
    assert abs(plain["voltage_measured_v"] - 60.0) < 1.0  # the next step sets its own voltage


def test_the_amplifier_switched_and_higher_voltage_damps_more(switching_run: dict) -> None:
    commands = switching_run["docs"]["steps"][0]["voltage_commands"]
    samples = switching_run["samples"]
    step = samples[samples["step"] == 0]
    measured = step["voltage_v"].to_numpy()
    assert np.any(np.abs(measured - LOW_V) < 1.0) and np.any(np.abs(measured - HIGH_V) < 1.0), np.unique(measured)
    # peak |force| of each whole recorded phase (one motion cycle), 50 ms after its switch
    peaks: dict[float, list[float]] = {LOW_V: [], HIGH_V: []}
    ends = [c["time_s"] for c in commands[1:]] + [math.inf]
    for command, end_s in zip(commands, ends, strict=True):
        phase = step[(step["time_s"] >= command["time_s"] + 0.05) & (step["time_s"] < end_s)]
        if len(phase) >= 0.8 * (HALF_PERIOD_S - 0.05) * RATE_HZ:
            peaks[command["voltage_v"]].append(float(phase["force_n"].abs().max()))
    assert peaks[LOW_V] and peaks[HIGH_V], peaks
    # rig/sim/damper: more voltage -> more stack extension -> smaller valve gap -> more damping
    assert min(peaks[HIGH_V]) > 1.2 * max(peaks[LOW_V]), peaks


# bad input ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("switch", "field", "limit"), [
    ({"voltage_v": 151, "half_period_s": 0.5}, "sequence.steps[0].voltage_switch.voltage_v", 150),
    ({"voltage_v": -21, "half_period_s": 0.5}, "sequence.steps[0].voltage_switch.voltage_v", -20),
    ({"voltage_v": 100, "half_period_s": 0.04}, "sequence.steps[0].voltage_switch.half_period_s", 0.05),
    ({"voltage_v": 100, "half_period_s": 61}, "sequence.steps[0].voltage_switch.half_period_s", 60),
    ({"voltage_v": 100, "half_period_s": 1.5}, "sequence.steps[0].voltage_switch.half_period_s", 1.5),  # = duration
    ({"voltage_v": 100}, "sequence.steps[0].voltage_switch.half_period_s", None),
    ({"voltage_v": 100, "half_period_s": 0.5, "period_s": 1}, "sequence.steps[0].voltage_switch.period_s", None),
])
def test_bad_voltage_switch_is_422_naming_field_and_limit(api, switch: dict, field: str, limit) -> None:
    sequence = short_sequence(steps=1)  # 1 warm-up + 2 cycles at 2 Hz: 1.5 s
    sequence["steps"][0]["voltage_switch"] = switch
    response = api.post("/runs", json={"sequence": sequence})
    assert response.status_code == 422, response.text
    items = [item for item in response.json()["detail"] if item["field"] == field]
    assert items, response.json()
    assert field in items[0]["message"]
    if limit is not None:
        assert items[0]["limit"] == pytest.approx(limit)
    assert not [r for r in api.get("/runs").json() if r["state"] == "queued"]


# safe exit ---------------------------------------------------------------------------------------------
def test_abort_mid_switching_leaves_amplifier_at_0_v_and_actuator_held(api) -> None:
    sim = api.service.sim
    run_id = start(api, switching_sequence(cycles=40, half_period_s=0.3, plain_step_v=None))

    def switched_high():
        return abs(sim.truth()["amplifier_voltage_v"] - HIGH_V) < 1.0
    api.wait(switched_high, 20, "the amplifier at the switch voltage during the motion")
    assert sim.truth()["rig_state"] == 2  # RUNNING
    assert api.post(f"/runs/{run_id}/abort", json={"reason": "abort mid-switch"}).status_code == 202
    view = api.wait_state(run_id, TERMINAL, 10)
    assert view["state"] == "aborted" and view["reason"] == "abort mid-switch"
    deadline = time.monotonic() + 2.0
    while not (abs(sim.truth()["amplifier_voltage_v"]) < 1.0 and sim.truth()["rig_state"] != 2):
        assert time.monotonic() < deadline, sim.truth()
        time.sleep(0.02)
    time.sleep(0.5)  # and it stays so: no late switch command after the safe state
    truth = sim.truth()
    assert abs(truth["amplifier_voltage_v"]) < 1.0 and truth["rig_state"] != 2, truth
    assert api.get(f"/runs/{run_id}/documents").json()["steps"] == []


def test_estop_mid_switching_leaves_amplifier_at_0_v(api) -> None:
    sim = api.service.sim
    run_id = start(api, switching_sequence(cycles=40, half_period_s=0.3, plain_step_v=None))
    api.wait(lambda: abs(sim.truth()["amplifier_voltage_v"] - HIGH_V) < 1.0, 20, "the switch voltage")
    time.sleep(0.25)  # the next switch (back to LOW_V, then HIGH_V again) is near: e-stop around it
    assert api.post("/rig/estop", role="viewer", json={"reason": "e-stop mid-switch"}).status_code == 202
    assert api.wait_state(run_id, TERMINAL, 10)["state"] == "aborted"
    time.sleep(0.5)  # no switch command after the e-stop re-energises the stack
    truth = sim.truth()
    assert abs(truth["amplifier_voltage_v"]) < 1.0 and truth["rig_state"] != 2, truth


# the sample-log recorder -------------------------------------------------------------------------------
def test_record_sample_logs_records_a_switching_characterisation(tmp_path: Path) -> None:
    from pzdrig.service.tools.record_sample_logs import characterisation, record

    with pytest.raises(ValueError, match="--half-period-s"):
        characterisation("x", 2, 1, 0, 200.0, voltage_switch_v=150.0)
    target = record(tmp_path, "input-lag-sim", voltages=2, cycles=2, warmup_cycles=0, sample_rate_hz=200.0,
                    voltage_switch_v=150.0, half_period_s=0.5)
    steps = json.loads((target / "run.json").read_text())["steps"]
    assert [s["voltage_v"] for s in steps] == [-20.0, 150.0]
    for step in steps:
        assert [c["voltage_v"] for c in step["voltage_commands"]][:3] == [step["voltage_v"], 150.0, step["voltage_v"]]
    data = pd.read_csv(target / "data.csv")
    assert set(data["step"]) == {0, 1} and len(data) == 2 * 2 * 200
