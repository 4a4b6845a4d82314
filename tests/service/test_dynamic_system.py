"""A short ``dynamic-identification`` run (the template shrunk by its fields) through the real service
on the in-process simulated rig: streamed references, input patterns, the monitor's columns and the
command list, read back from the Parquet export."""

from __future__ import annotations

import io
import time

import numpy as np
import pyarrow.parquet as pq
import pytest
from pzdrig.service.sequences import SequenceStep

from tests.service.conftest import TERMINAL

RATE_HZ = 2000.0
SHRUNK = {"damper_id": "pzd-sim", "level_voltages_v": [0.0, 150.0], "sine_frequency_hz": 2.0, "sine_amplitude_mm": 5.0,
          "sine_warmup_cycles": 0, "sine_cycles": 1, "velocities_mm_s": [50.0], "amplitude_mm": 10.0,
          "triangle_cycles": 1, "random_duration_s": 3.0, "random_warmup_s": 0.5, "random_rms_mm": 2.0}
SETTLED_AFTER_COMMAND_S = 0.03   # the amplifier (10 kV/s slew, first-order lag) has settled 30 ms after a command


@pytest.fixture(scope="module")
def dynamic_run(sim_api) -> dict:
    sim_api.settle_idle()
    built = sim_api.post("/sequences/templates/dynamic-identification", role="viewer", json=SHRUNK)
    assert built.status_code == 200, built.text
    sequence = built.json()
    assert sequence["sample_rate_hz"] == RATE_HZ and sequence["monitor"] is True
    run = sim_api.post("/runs", json={"sequence": sequence})
    assert run.status_code == 202, run.text
    run_id = run.json()["id"]
    view = sim_api.wait_state(run_id, TERMINAL, 180)
    assert view["state"] == "completed", (view["reason"], view)
    docs = sim_api.get(f"/runs/{run_id}/documents").json()
    table = pq.read_table(io.BytesIO(sim_api.get(f"/runs/{run_id}/data.parquet").content)).to_pandas()
    return {"id": run_id, "sequence": sequence, "docs": docs, "samples": table}


def test_every_step_is_recorded_with_the_monitor_columns(dynamic_run: dict) -> None:
    steps, samples = dynamic_run["docs"]["steps"], dynamic_run["samples"]
    kinds = [step["motion"]["kind"] for step in steps]
    assert kinds == ["sine", "sine", "triangle", "random", "random", "random"]
    for column in ("stack_voltage_v", "stack_current_a", "displacement_setpoint_m", "voltage_command_v"):
        assert column in samples.columns
    assert set(samples["step"]) == set(range(len(steps)))
    # the monitor was on: every recorded sample carries the measured stack voltage and the setpoint
    assert samples["stack_voltage_v"].notna().mean() > 0.99, samples["stack_voltage_v"].isna().sum()
    assert samples["displacement_setpoint_m"].notna().mean() > 0.99
    assert samples["voltage_command_v"].notna().all()
    for step in steps[3:]:
        own = samples[samples["step"] == step["index"]]
        # the whole motion (minus warmup_s) was recorded, up to the stream's end
        assert step["stream_state"] == "DONE"
        assert len(own) >= (step["duration_s"] - step["warmup_s"]) * RATE_HZ * 0.98, (len(own), step)
        assert step["discarded_samples"] == pytest.approx(step["warmup_s"] * RATE_HZ, abs=1)


def test_voltage_command_column_follows_the_command_list(dynamic_run: dict) -> None:
    samples = dynamic_run["samples"]
    for step in dynamic_run["docs"]["steps"][2:]:
        commands = step["voltage_commands"]
        assert step["input"]["kind"] in ("steps", "telegraph", "random") and len(commands) > 3
        own = samples[samples["step"] == step["index"]]
        times = np.array([c["time_s"] for c in commands])
        voltages = np.array([c["voltage_v"] for c in commands])
        # in order; two commands may share a time_s: when the reader delivers a backlog of samples (a loaded
        # host) or a late command meets the next, no sample separates them (the column shows the later)
        assert np.all(np.diff(times) >= 0)
        in_force = voltages[np.searchsorted(times, own["time_s"].to_numpy(), side="right") - 1]
        np.testing.assert_array_equal(own["voltage_command_v"].to_numpy(), in_force)
        # the commands left on time (host clock: late by thread scheduling only, under the 20 ms loop
        # period even on a loaded machine; none skipped) and their spacing on the samples' clock is the
        # schedule's within that + 2 sample periods + 10 ms of CAN delivery jitter
        timing = step["input_timing"]
        assert timing["commands_skipped"] == 0 and timing["late_max_s"] < 0.020, timing
        schedule = SequenceStep.model_validate(dynamic_run["sequence"]["steps"][step["index"]]).voltage_schedule()
        assert [v for _, v in schedule] == voltages.tolist()
        spacing_error = np.diff(times) - np.diff([t for t, _ in schedule])
        assert np.all(np.abs(spacing_error) <= 0.020 + 2 / RATE_HZ + 0.010), spacing_error
        # and the measured stack voltage followed them
        since = own["time_s"].to_numpy() - times[np.searchsorted(times, own["time_s"].to_numpy(), side="right") - 1]
        settled = own[since > SETTLED_AFTER_COMMAND_S]
        error = (settled["stack_voltage_v"] - settled["voltage_command_v"]).abs()
        assert error.median() < 2.0, (step["index"], error.describe())


def test_displacement_follows_the_streamed_setpoint(dynamic_run: dict) -> None:
    samples = dynamic_run["samples"]
    for step in dynamic_run["docs"]["steps"][2:]:
        own = samples[samples["step"] == step["index"]]
        setpoint, x = own["displacement_setpoint_m"].to_numpy(), own["displacement_m"].to_numpy()
        rms = float(np.sqrt(np.mean(setpoint ** 2)))
        assert rms > 1e-3, (step["index"], rms)
        # the servo follows its reference a fixed delay later (measured: 10 ms on the simulator, where the
        # plain difference is 9 % of the r.m.s. on the triangle, 26-28 % on the 8 Hz random records):
        # shifted by its best delay (<= 20 ms), the displacement is the setpoint within 5 % r.m.s.
        shifted = [float(np.sqrt(np.mean((x[k:] - setpoint[: len(setpoint) - k]) ** 2)))
                   for k in range(int(0.05 * RATE_HZ))]
        best = int(np.argmin(shifted))
        assert best / RATE_HZ <= 0.020 and shifted[best] < 0.05 * rms, (step["index"], best, shifted[best], rms)


@pytest.mark.parametrize("how", ["abort", "estop"])
def test_an_abort_or_estop_mid_stream_leaves_the_rig_held_at_0_v(api, how: str) -> None:
    sim = api.service.sim
    sequence = {"name": "stream stop", "damper_id": "pzd-sim", "sample_rate_hz": 1000.0, "steps": [{
        "voltage_v": 0.0, "excitation": {"kind": "random", "rms_mm": 2.0, "band_high_hz": 5.0, "duration_s": 20.0},
        "input": {"kind": "telegraph", "levels_v": [0.0, 120.0], "dwell_s": 0.1, "seed": 1}}]}
    run = api.post("/runs", json={"sequence": sequence})
    assert run.status_code == 202, run.text
    run_id = run.json()["id"]
    api.wait(lambda: api.service.rig.setpoint_progress().state == "PLAYING"
             and abs(sim.truth()["amplifier_voltage_v"] - 120.0) < 1.0, 20, "streaming at 120 V")
    if how == "abort":
        assert api.post(f"/runs/{run_id}/abort", json={"reason": "abort mid-stream"}).status_code == 202
    else:
        assert api.post("/rig/estop", role="viewer", json={"reason": "e-stop mid-stream"}).status_code == 202
    assert api.wait_state(run_id, TERMINAL, 10)["state"] == "aborted"
    api.wait(lambda: abs(sim.truth()["amplifier_voltage_v"]) < 1.0 and sim.truth()["rig_state"] != 2, 2.0,
             "0 V and the actuator no longer running")
    played = api.service.rig.setpoint_progress().points_played
    time.sleep(0.5)  # and it stays so: no late command, no point played after the stop
    truth = sim.truth()
    assert abs(truth["amplifier_voltage_v"]) < 1.0 and truth["rig_state"] != 2, truth
    assert api.service.rig.setpoint_progress().points_played == played
