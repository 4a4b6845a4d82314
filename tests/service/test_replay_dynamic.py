"""Replay of a dynamic run's CAN log (a streamed step with an input pattern, the monitor on, then a sine
at constant voltage) on the in-process simulated rig: the replayed monitor columns and
``voltage_command_v`` equal the recorded ones sample for sample; a SAMPLE_MONITOR frame cut out of the
log gives NaN for its sample only, as live."""

from __future__ import annotations

import shutil
from pathlib import Path

import can
import numpy as np
import pandas as pd
import pytest
from pzdrig.rig.protocol.codec import SampleMonitorDecoder
from pzdrig.service.replay import replay_run
from pzdrig.service.storage.db import Database
from pzdrig.service.storage.run_store import read_run_json, read_run_samples

from tests.service.conftest import TERMINAL

RATE_HZ = 1000.0
WINDOW_SHIFT_S = 0.05  # the replayed window opens at the logged command frame; the live one just before it was sent
SWITCH_LEAD_MAX_S = 0.05  # a voltage_switch's amplifier reply time (serial round trip), loaded host
REPLAYED = ["stack_voltage_v", "stack_current_a", "displacement_setpoint_m", "voltage_command_v"]
SEQUENCE = {"name": "replay dynamic", "damper_id": "pzd-sim", "sample_rate_hz": RATE_HZ, "monitor": True, "steps": [
    {"voltage_v": 0.0, "warmup_s": 0.2,
     "excitation": {"kind": "random", "rms_mm": 2.0, "band_high_hz": 5.0, "duration_s": 2.0, "seed": 3},
     "input": {"kind": "telegraph", "levels_v": [0.0, 120.0], "dwell_s": 0.1, "seed": 1}},
    {"voltage_v": 60.0, "warmup_cycles": 0, "cycles": 1,
     "excitation": {"kind": "sine", "frequency_hz": 2.0, "amplitude_mm": 5.0}},
    {"voltage_v": 30.0, "warmup_cycles": 0, "cycles": 2, "voltage_switch": {"voltage_v": 90.0, "half_period_s": 0.2},
     "excitation": {"kind": "sine", "frequency_hz": 2.0, "amplitude_mm": 5.0}}]}


@pytest.fixture(scope="module")
def dynamic_run(sim_api) -> dict:
    sim_api.settle_idle()
    run = sim_api.post("/runs", json={"sequence": SEQUENCE})
    assert run.status_code == 202, run.text
    run_id = run.json()["id"]
    view = sim_api.wait_state(run_id, TERMINAL, 90)
    assert view["state"] == "completed", (view["reason"], view)
    directory = Path(sim_api.service.settings.runs_dir) / run_id
    return {"id": run_id, "docs": sim_api.get(f"/runs/{run_id}/documents").json(), "dir": directory,
            "samples": read_run_samples(directory).to_pandas()}


def merged(original: pd.DataFrame, replayed: pd.DataFrame) -> pd.DataFrame:
    """The samples both captures recorded (the same frames: the windows may be a few samples apart)."""
    return original.merge(replayed, on=["time_s", "step", "sample_counter"], suffixes=("", "_replay"))


def test_replay_fills_the_monitor_columns_and_the_command_in_force(sim_api, dynamic_run: dict) -> None:
    original = dynamic_run["samples"]
    # the recording is worth comparing: the monitor was on and the telegraph switched the command
    assert original["stack_voltage_v"].notna().mean() > 0.99
    assert sorted(original[original["step"] == 0]["voltage_command_v"].unique()) == [0.0, 120.0]
    assert original[original["step"] == 1]["voltage_command_v"].unique().tolist() == [60.0]
    response = sim_api.post(f"/runs/{dynamic_run['id']}/replay")
    assert response.status_code == 201, response.text
    replay = response.json()
    assert replay["state"] == "completed", replay
    replayed = read_run_samples(Path(sim_api.service.settings.runs_dir) / replay["id"]).to_pandas()
    both = merged(original, replayed)
    for step in (0, 1, 2):
        own = original[original["step"] == step]
        common = both[both["step"] == step]
        # measured 2-3 samples apart (the live window opens just before the first command frame is logged)
        assert len(common) >= len(own) - WINDOW_SHIFT_S * RATE_HZ, (step, len(common), len(own))
    for column in REPLAYED:  # sample for sample, NaN where live had NaN
        exact = both[both["step"] < 2] if column == "voltage_command_v" else both
        np.testing.assert_array_equal(exact[column + "_replay"].to_numpy(), exact[column].to_numpy(), err_msg=column)
    np.testing.assert_array_equal(both["displacement_m_replay"].to_numpy(), both["displacement_m"].to_numpy())
    # several command switches fall in the compared samples (so the column's changes were placed exactly)
    switches = np.count_nonzero(np.diff(both[both["step"] == 0]["voltage_command_v"].to_numpy()))
    assert switches >= 5, switches
    # a voltage_switch step lists the sample before each switch was sent: the replay switches at the next
    # sample, never after the live column, and ahead of it by the amplifier's reply time only
    switching = both[both["step"] == 2]
    live, replayed_v = switching["voltage_command_v"].to_numpy(), switching["voltage_command_v_replay"].to_numpy()
    assert np.count_nonzero(np.diff(live)) >= 3 and np.count_nonzero(np.diff(replayed_v)) == np.count_nonzero(np.diff(live))
    # (measured on the simulator: equal, its amplifier replies within a sample period)
    ahead = np.flatnonzero(live != replayed_v)
    switch_at = np.append(np.flatnonzero(np.diff(live)) + 1, len(live))
    lead = switch_at[np.searchsorted(switch_at, ahead, side="right")] - ahead
    assert np.all(lead >= 1) and np.all(lead <= SWITCH_LEAD_MAX_S * RATE_HZ), (ahead, lead)
    assert np.array_equal(replayed_v[ahead], live[np.minimum(ahead + lead, len(live) - 1)])
    docs = sim_api.get(f"/runs/{replay['id']}/documents").json()
    assert docs["steps"][0]["voltage_commands"] == dynamic_run["docs"]["steps"][0]["voltage_commands"]


def test_a_monitor_frame_missing_from_the_log_gives_nan_for_its_sample(dynamic_run: dict, tmp_path: Path) -> None:
    source_id = dynamic_run["id"]
    runs_dir = tmp_path / "runs"
    copy = runs_dir / source_id
    copy.mkdir(parents=True)
    shutil.copy(dynamic_run["dir"] / "run.json", copy / "run.json")
    monitor = SampleMonitorDecoder()
    recorded = set(dynamic_run["samples"]["sample_counter"])
    dropped: set[int] = set()
    writer = can.Logger(str(copy / "can.blf"))
    with can.LogReader(str(dynamic_run["dir"] / "can.blf")) as reader:
        for msg in reader:
            if msg.arbitration_id == monitor.frame_id:
                counter = monitor.decode(msg.data)[0]
                # every 97th recorded sample, and a run of 3 in a row, lose their monitor frame
                if counter in recorded and (counter % 97 == 0 or (counter - 1234) % 65536 < 3):
                    dropped.add(counter)
                    continue
            writer.on_message_received(msg)
    writer.stop()
    assert len(dropped) >= 20
    db = Database(tmp_path / "db.sqlite")
    try:
        result = replay_run(db, runs_dir, source_id, "replay-cut", None, 0.25)
    finally:
        db.close()
    assert result["state"] == "completed", result
    assert "SAMPLE_MONITOR" in read_run_json(runs_dir / "replay-cut")["stop"]["reason"]
    replayed = read_run_samples(runs_dir / "replay-cut").to_pandas()
    both = merged(dynamic_run["samples"], replayed)
    cut = both["sample_counter"].isin(dropped).to_numpy()
    assert cut.sum() >= 0.5 * len(dropped), (cut.sum(), len(dropped))
    for column in REPLAYED[:3]:
        assert both.loc[cut, column].notna().all() and both.loc[cut, column + "_replay"].isna().all(), column
        np.testing.assert_array_equal(both.loc[~cut, column + "_replay"].to_numpy(), both.loc[~cut, column].to_numpy())
    np.testing.assert_array_equal(both["voltage_command_v_replay"].to_numpy(), both["voltage_command_v"].to_numpy())


def test_sample_clock_unwraps_as_the_capture_and_commands_take_effect_at_their_sample() -> None:
    from pzdrig.service.replay_inputs import CommandsInForce, SampleClock
    from pzdrig.service.sequences import SequenceStep

    clock = SampleClock(1000.0)
    assert [clock.time_s(c) for c in (65534, 65535, 0, 0, 3)] == [65.534, 65.535, 65.536, 65.536, 65.539]
    step = SequenceStep.model_validate(SEQUENCE["steps"][0])
    doc = {"voltage_commands": [{"time_s": 0.1, "voltage_v": 0.0}, {"time_s": 0.5, "voltage_v": 120.0},
                                {"time_s": None, "voltage_v": 30.0}, {"time_s": 0.9, "voltage_v": 0.0}]}
    commands = CommandsInForce.for_step(step, doc)
    assert [commands.at(t) for t in (0.0, 0.499, 0.5, 0.899, 0.9, 5.0)] == [0.0, 0.0, 120.0, 120.0, 0.0, 0.0]
    switching = CommandsInForce.for_step(SequenceStep.model_validate(SEQUENCE["steps"][2]), doc)
    assert [switching.at(t) for t in (0.5, 0.501)] == [0.0, 120.0]  # listed at the sample before the switch
    assert CommandsInForce.for_step(SequenceStep.model_validate(SEQUENCE["steps"][1]), None).at(1.0) == 60.0
