"""Runs on the in-process simulated rig over the API: complete, pause, hold, resume, abort, e-stop,
queue, validation 422s, SSE, exports, replay."""

from __future__ import annotations

import io
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from tests.service.conftest import TERMINAL, short_sequence

EXPORT_COLUMNS = ["time_s", "displacement_m", "velocity_m_s", "force_n", "voltage_v", "damper_temperature_c", "step",
                  "stack_voltage_v", "stack_current_a", "displacement_setpoint_m", "voltage_command_v"]


def start(api, sequence: dict) -> str:
    response = api.post("/runs", json={"sequence": sequence})
    assert response.status_code == 202, response.text
    assert response.headers["location"] == f"/api/v1/runs/{response.json()['id']}"
    return response.json()["id"]


def assert_rig_safe(api) -> None:
    def safe():
        status = api.get("/rig/status").json()
        voltage = status["measured_voltage_v"]
        return status["rig"]["state"] != "RUNNING" and voltage is not None and abs(voltage) < 1.0
    api.wait(safe, 5.0, "rig safe (not RUNNING, amplifier ~0 V)")


@pytest.fixture(scope="module")
def completed_run(sim_api) -> str:
    sim_api.settle_idle()
    run_id = start(sim_api, short_sequence(steps=2))
    view = sim_api.wait_state(run_id, TERMINAL, 60)
    assert view["state"] == "completed", (view["reason"], view)
    return run_id


def test_completed_run_records_exact_samples_and_metadata(sim_api, completed_run: str) -> None:
    view = sim_api.get(f"/runs/{completed_run}").json()
    assert view["progress"] == pytest.approx(1.0) and view["operator"] == "user-operator"
    docs = sim_api.get(f"/runs/{completed_run}/documents").json()
    start_doc = docs["start"]
    for key in ("pzdrig_version", "dbc_sha256", "rig_config", "limits", "operator", "sequence", "time"):
        assert start_doc[key] not in (None, ""), key
    assert docs["stop"]["exit_status"] == "completed" and docs["stop"]["counter_gaps"] == 0
    assert [s["index"] for s in docs["steps"]] == [0, 1]
    for step in docs["steps"]:
        assert step["samples"] == 2 * 500 / 2.0  # cycles * rate / f
        assert step["discarded_samples"] == 250
        assert math.isfinite(step["damper_temperature_start_c"]) and math.isfinite(step["damper_temperature_end_c"])
        # rig clock: samples == rate * recorded duration
        assert (step["last_time_s"] - step["first_time_s"]) * 500 + 1 == pytest.approx(step["samples"])
    assert abs(docs["steps"][1]["voltage_measured_v"] - 60.0) < 1.0
    run_dir = Path(sim_api.service.settings.runs_dir) / completed_run
    assert (run_dir / "can.blf").stat().st_size > 1000
    segments = sorted((run_dir / "samples").glob("segment-*.parquet"))
    table = pq.read_table(segments[0])
    assert table.column_names == ["time_s", "sample_counter", *EXPORT_COLUMNS[1:]]


def test_exports_csv_parquet_mf4(sim_api, completed_run: str) -> None:
    csv = pd.read_csv(io.StringIO(sim_api.get(f"/runs/{completed_run}/data.csv").text))
    assert list(csv.columns) == EXPORT_COLUMNS and len(csv) == 1000
    assert set(csv["step"]) == {0, 1}
    assert csv["displacement_m"].abs().max() == pytest.approx(0.010, rel=0.15)  # SI: 10 mm amplitude in m
    assert csv.groupby("step")["voltage_v"].mean().round().tolist() == [0.0, 60.0]
    parquet = pq.read_table(io.BytesIO(sim_api.get(f"/runs/{completed_run}/data.parquet").content))
    assert parquet.column_names == EXPORT_COLUMNS and parquet.num_rows == 1000
    np.testing.assert_allclose(parquet.column("force_n").to_numpy(), csv["force_n"].to_numpy(), rtol=1e-6)
    response = sim_api.get(f"/runs/{completed_run}/data.mf4")
    assert response.status_code == 200
    from asammdf import MDF

    with tempfile.NamedTemporaryFile(suffix=".mf4") as handle:
        handle.write(response.content)
        handle.flush()
        mdf = MDF(handle.name)
        force = mdf.get("force_n")
        assert force.unit == "N" and len(force.samples) == 1000
        np.testing.assert_allclose(force.timestamps, csv["time_s"].to_numpy(), atol=1e-9)
        stack = mdf.get("stack_voltage_v")  # the monitor (on at 500 Hz): the measured stack voltage per sample
        assert stack.unit == "V" and np.isfinite(stack.samples).mean() > 0.99
        np.testing.assert_allclose(stack.samples, csv["stack_voltage_v"].to_numpy(), atol=1e-6)
        assert mdf.get("voltage_command_v").unit == "V"
        mdf.close()
    assert csv.groupby("step")["voltage_command_v"].unique().map(list).tolist() == [[0.0], [60.0]]
    png = sim_api.get(f"/runs/{completed_run}/plots/loops.png", params={"kind": "fx"})
    assert png.headers["content-type"] == "image/png" and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    summary = sim_api.get(f"/runs/{completed_run}/summary").json()
    assert [s["samples"] for s in summary] == [500, 500] and all(s["energy_j"] > 0 for s in summary)


def test_replay_of_can_log_reproduces_capture(sim_api, completed_run: str) -> None:
    response = sim_api.post(f"/runs/{completed_run}/replay")
    assert response.status_code == 201, response.text
    replay = response.json()
    assert replay["state"] == "completed" and replay["samples"] == 1000
    original = pd.read_csv(io.StringIO(sim_api.get(f"/runs/{completed_run}/data.csv").text))
    replayed = pd.read_csv(io.StringIO(sim_api.get(f"/runs/{replay['id']}/data.csv").text))
    assert len(replayed) == len(original)
    # the frames are the same, so the decoded samples are identical (window may shift by <= 1 frame)
    overlap = np.intersect1d(original["time_s"].round(6), replayed["time_s"].round(6))
    assert len(overlap) >= len(original) - 4
    merged = original.merge(replayed, on=["time_s", "step"], suffixes=("", "_replay"))
    np.testing.assert_array_equal(merged["force_n"], merged["force_n_replay"])
    np.testing.assert_array_equal(merged["displacement_m"], merged["displacement_m_replay"])
    assert sim_api.get(f"/runs/{replay['id']}").json()["source_run_id"] == completed_run


def test_pause_takes_effect_at_step_boundary_then_resume(api) -> None:
    run_id = start(api, short_sequence(steps=2))
    api.wait(lambda: api.get(f"/runs/{run_id}").json()["state"] == "running", 15, "running")
    assert api.post(f"/runs/{run_id}/pause").status_code == 202
    view = api.wait_state(run_id, {"paused", *TERMINAL}, 20)
    assert view["state"] == "paused" and view["step"] == 0
    docs = api.get(f"/runs/{run_id}/documents").json()
    assert [s["index"] for s in docs["steps"]] == [0]  # step 0 finished completely before pausing
    assert_rig_safe_hold(api)
    time.sleep(0.5)
    assert api.get(f"/runs/{run_id}").json()["state"] == "paused"
    assert api.post(f"/runs/{run_id}/resume").status_code == 202
    assert api.wait_state(run_id, TERMINAL, 30)["state"] == "completed"
    assert [s["samples"] for s in api.get(f"/runs/{run_id}/documents").json()["steps"]] == [500, 500]


def assert_rig_safe_hold(api) -> None:
    api.wait(lambda: api.get("/rig/status").json()["rig"]["state"] != "RUNNING", 5, "actuator stopped")


def test_hold_is_immediate_and_step_is_repeated(api) -> None:
    run_id = start(api, short_sequence(steps=1, cycles=3))
    api.wait(lambda: (api.get(f"/runs/{run_id}").json()["samples"] or 0) > 50, 20, "recording")
    t0 = time.monotonic()
    assert api.post(f"/runs/{run_id}/hold").status_code == 202
    api.wait(lambda: api.get("/rig/status").json()["rig"]["state"] != "RUNNING", 2, "rig left RUNNING")
    assert time.monotonic() - t0 < 1.0
    assert api.wait_state(run_id, {"paused", *TERMINAL}, 10)["state"] == "paused"
    run_dir = Path(api.service.settings.runs_dir) / run_id
    assert list((run_dir / "discarded").glob("segment-*.parquet"))
    assert api.post(f"/runs/{run_id}/resume").status_code == 202
    assert api.wait_state(run_id, TERMINAL, 30)["state"] == "completed"
    csv = pd.read_csv(io.StringIO(api.get(f"/runs/{run_id}/data.csv").text))
    assert len(csv) == 3 * 500 / 2  # only the repeated, complete attempt is in the data
    assert np.all(np.diff(csv["time_s"]) > 0)


def test_abort_leaves_rig_safe(api) -> None:
    run_id = start(api, short_sequence(steps=3, first_voltage_v=100.0, voltage_step_v=10.0))
    api.wait(lambda: (api.get(f"/runs/{run_id}").json()["samples"] or 0) > 20, 20, "recording")
    assert api.post(f"/runs/{run_id}/abort", json={"reason": "test abort"}).status_code == 202
    view = api.wait_state(run_id, TERMINAL, 10)
    assert view["state"] == "aborted" and view["reason"] == "test abort"
    assert_rig_safe(api)
    assert api.post(f"/runs/{run_id}/resume").status_code == 409
    docs = api.get(f"/runs/{run_id}/documents").json()
    assert docs["stop"]["exit_status"] == "aborted"


def test_estop_bypasses_queue_and_latches(api) -> None:
    first = start(api, short_sequence(steps=2, first_voltage_v=120.0, voltage_step_v=10.0))
    second = start(api, short_sequence(steps=1))
    assert api.get(f"/runs/{second}").json()["queue_position"] == 0
    api.wait(lambda: (api.get(f"/runs/{first}").json()["samples"] or 0) > 20, 20, "recording")
    response = api.post("/rig/estop", role="viewer", json={"reason": "test e-stop"})
    assert response.status_code == 202 and response.json()["aborted_run_id"] == first
    view = api.wait_state(first, TERMINAL, 10)
    assert view["state"] == "aborted" and view["reason"].startswith("e-stop: test e-stop")
    status = api.get("/rig/status").json()
    assert status["estop_latched"] is True and any(f["code"] == "ESTOP" for f in status["faults"])
    link = status["can_link"]  # the rig's public link figures, not a reach into its CAN link
    assert link["reader_alive"] and link["heartbeat_alive"] and link["frames_received"] > 0
    assert status["heartbeat_max_interval_s"] == link["heartbeat_max_interval_s"] > 0
    assert status["measured_voltage_age_s"] is not None and status["measured_voltage_age_s"] >= 0
    assert_rig_safe(api)
    time.sleep(0.5)
    assert api.get(f"/runs/{second}").json()["state"] == "queued"  # latch holds the queue
    assert api.post("/rig/reset").status_code == 200
    assert api.wait_state(second, TERMINAL, 30)["state"] == "completed"


def test_sse_streams_state_progress_and_samples(api) -> None:
    run_id = start(api, short_sequence(steps=1))
    events: dict[str, list] = {}
    with api.client.stream("GET", f"/api/v1/runs/{run_id}/events", headers=api.headers("viewer"),
                           params={"max_seconds": 8}) as response:
        assert response.headers["content-type"].startswith("text/event-stream")
        event = None
        for line in response.iter_lines():
            if line.startswith("event: "):
                event = line[7:]
            elif line.startswith("data: ") and event:
                events.setdefault(event, []).append(json.loads(line[6:]))
                if event == "state" and events[event][-1]["state"] in TERMINAL:
                    break
    assert [e["state"] for e in events["state"]][-1] == "completed"
    assert "running" in [e["state"] for e in events["state"]]
    assert events["progress"] and events["sample"] and events["document.step"]
    assert all(e["run_id"] == run_id for e in events["sample"])
    assert len(events["sample"]) <= 500 / 25 * 1.5 + 5  # decimated to ~20 Hz


@pytest.mark.parametrize(("mutate", "field", "limit"), [
    (lambda s: s["steps"][0].update(voltage_v=200), "sequence.steps[0].voltage_v", 150),
    (lambda s: s["steps"][0].update(voltage_v=-30), "sequence.steps[0].voltage_v", -20),
    (lambda s: s.update(sample_rate_hz=10000), "sequence.sample_rate_hz", 5000),
    (lambda s: s.update(steps=[]), "sequence.steps", 1),
    (lambda s: s.update(steps=s["steps"] * 201), "sequence.steps", 200),
    (lambda s: s["steps"][0]["excitation"].update(amplitude_mm=70), "sequence.steps[0].excitation.amplitude_mm", 50),
    (lambda s: s["steps"][0]["excitation"].update(frequency_hz=20, amplitude_mm=10),
     "sequence.steps[0].excitation.frequency_hz", None),
])
def test_validation_422_names_field_and_limit(api, mutate, field: str, limit) -> None:
    sequence = short_sequence(steps=1)
    mutate(sequence)
    response = api.post("/runs", json={"sequence": sequence})
    assert response.status_code == 422, response.text
    body = response.json()
    assert body["error"] == "validation_error"
    items = [item for item in body["detail"] if item["field"] == field]
    assert items, body
    assert field in items[0]["message"]
    if limit is not None:
        assert items[0]["limit"] == pytest.approx(limit)
    else:  # the rig's velocity limit, whatever it is configured to
        velocity_mm_s = api.service.rig.limits.velocity_limit_m_s * 1e3
        assert items[0]["limit"] == pytest.approx(velocity_mm_s) and "2*pi*f*A" in items[0]["message"]
    assert not [r for r in api.get("/runs").json() if r["state"] == "queued"]


def test_stored_sequence_and_template_run(api) -> None:
    built = api.post("/sequences/templates/characterisation", role="viewer",
                     json={"voltage_steps": 3, "cycles": 1, "warmup_cycles": 0, "frequency_hz": 2,
                           "amplitude_mm": 5, "sample_rate_hz": 200})
    assert built.status_code == 200, built.text
    assert [s["voltage_v"] for s in built.json()["steps"]] == [-20.0, 65.0, 150.0]
    bad = api.post("/sequences/templates/characterisation", role="viewer", json={"voltage_max_v": 151})
    assert bad.status_code == 422 and bad.json()["detail"][0]["field"] == "voltage_max_v"
    stored = api.post("/sequences", json={"sequence": built.json()})
    assert stored.status_code == 201
    run = api.post("/runs", json={"sequence_id": stored.json()["id"]})
    assert run.status_code == 202
    assert api.wait_state(run.json()["id"], TERMINAL, 30)["state"] == "completed"
    assert api.post("/runs", json={"sequence_id": 99999}).status_code == 404
    both = api.post("/runs", json={"sequence_id": 1, "sequence": built.json()})
    assert both.status_code == 422 and "exactly one" in both.json()["detail"][0]["message"]


def test_input_lag_template_switches_every_step(api) -> None:
    built = api.post("/sequences/templates/input-lag", role="viewer",
                     json={"voltage_steps": 3, "cycles": 2, "warmup_cycles": 1, "switch_voltage_v": 30,
                           "half_period_s": 0.2})
    assert built.status_code == 200, built.text
    steps = built.json()["steps"]
    assert [s["voltage_v"] for s in steps] == [-20.0, 65.0, 150.0]
    assert all(s["voltage_switch"] == {"voltage_v": 30.0, "half_period_s": 0.2} for s in steps)
    for field, value in (("switch_voltage_v", 151), ("half_period_s", 0.01)):
        bad = api.post("/sequences/templates/input-lag", role="viewer", json={field: value})
        assert bad.status_code == 422 and bad.json()["detail"][0]["field"] == field, bad.text
    # a half period not below the step's duration (3 cycles at 1 Hz = 3 s): refused, field and limit named
    long = api.post("/sequences/templates/input-lag", role="viewer",
                    json={"voltage_steps": 1, "cycles": 2, "warmup_cycles": 1, "half_period_s": 5})
    assert long.status_code == 422
    assert long.json()["detail"][0]["field"] == "sequence.steps[0].voltage_switch.half_period_s", long.text
    assert long.json()["detail"][0]["limit"] == 3.0
    run = api.post("/runs", json={"sequence": built.json()})
    assert run.status_code == 202, run.text
    assert api.wait_state(run.json()["id"], TERMINAL, 60)["state"] == "completed"


def test_service_stop_mid_run_aborts_and_leaves_rig_safe(tmp_path: Path) -> None:
    """Shutdown is an exit path too: the active run ends `aborted`, the sim rig is not left moving."""
    from pzdrig.service.runtime import Service, new_run_id
    from pzdrig.service.sequences import Sequence
    from pzdrig.service.settings import Settings

    service = Service.build(Settings(data_dir=tmp_path, sim=True, flush_period_s=0.25))
    sim = service.sim
    service.start()
    run_id = new_run_id()
    service.engine.submit(run_id, Sequence.model_validate(short_sequence(steps=2, cycles=10, first_voltage_v=120.0,
                                                                         voltage_step_v=10.0)), "test")
    deadline = time.monotonic() + 20
    while service.engine.get(run_id).capture is None or service.engine.get(run_id).capture.samples_recorded < 100:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    assert sim.truth()["rig_state"] == 2  # RUNNING
    sim_stop, sim.stop = sim.stop, lambda: None  # keep the sim alive to look at it after the service stops
    try:
        service.stop()
        truth = sim.truth()
        assert truth["rig_state"] != 2, truth
        row = service.db.__class__(tmp_path / "pzdrig.sqlite3").get_run(run_id)
        assert row["state"] == "aborted" and row["reason"] == "service shutdown"
        deadline = time.monotonic() + 2.0
        while abs(sim.truth()["amplifier_voltage_v"]) > 1.0:  # amplifier discharged (from 120 V)
            assert time.monotonic() < deadline, sim.truth()
            time.sleep(0.02)
    finally:
        sim_stop()
