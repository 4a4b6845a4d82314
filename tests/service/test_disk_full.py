"""A capture whose disk fills up: a real small tmpfs under the run directories, a real capture.

The run must read ``failed`` with the store and the errno text, the rig must be safe at once, every
segment written before must open and hold exactly the samples flushed (0 lost before the last
flush), the CAN log must open up to its last flush, and the service must keep serving (and record a
next run once the disk has space again). Skips only where mounting a tmpfs is not permitted.
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
import time
from pathlib import Path

import can
import numpy as np
import pyarrow.parquet as pq
import pytest

from tests.service.conftest import ROLES, Api, short_sequence
from tests.service.small_fs import grow_tmpfs, small_tmpfs

SMALL_FS_SIZE = "256k"  # the run directories' filesystem: full within seconds at 1 kHz
VOLTAGE_V = 100.0      # the stack is charged during the capture: 0 V afterwards is the safe state's doing


class HubEvents:
    """Every live event of the service (the LiveHub's own subscription, on a loop of its own)."""

    def __init__(self, hub) -> None:
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self._thread.start()

        async def subscribe():
            return hub.subscribe(None)

        self.subscription = asyncio.run_coroutine_threadsafe(subscribe(), self.loop).result(5)

    def drain(self) -> list[tuple[str, dict]]:
        async def take():
            items = []
            while not self.subscription.queue.empty():
                items.append(self.subscription.queue.get_nowait())
            return items

        return [(event, json.loads(payload))
                for event, payload in asyncio.run_coroutine_threadsafe(take(), self.loop).result(5)]

    def close(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(5)


def unwrapped(counters: np.ndarray) -> np.ndarray:
    steps = np.diff(counters.astype(np.int64)) % (1 << 16)
    return np.concatenate([[0], np.cumsum(steps)])


def test_disk_full_mid_capture_fails_the_run_safely_and_keeps_what_was_flushed(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient
    from pzdrig.service.api.app import create_app
    from pzdrig.service.runtime import Service
    from pzdrig.service.settings import Settings

    data_dir = tmp_path / "data"  # the DB stays on a disk with space; only runs/ fills up
    with small_tmpfs(data_dir / "runs", SMALL_FS_SIZE) as runs_dir:
        service = Service.build(Settings(data_dir=data_dir, sim=True, flush_period_s=0.25))
        tokens = {role: service.db.add_user(f"user-{role}", role) for role in ROLES}
        with TestClient(create_app(service)) as client:
            api = Api(client, tokens, service)
            events = HubEvents(service.hub)
            try:
                _check_disk_full_run(api, service, events, runs_dir)
            finally:
                events.close()


def _check_disk_full_run(api: Api, service, events: HubEvents, runs_dir: Path) -> None:
    sequence = short_sequence(steps=1, frequency_hz=2.0, cycles=240, warmup_cycles=1, sample_rate_hz=1000.0,
                              amplitude_mm=10.0, first_voltage_v=VOLTAGE_V)  # 120 s if the disk had room
    response = api.post("/runs", json={"sequence": sequence})
    assert response.status_code == 202, response.text
    run_id = response.json()["id"]
    started = time.monotonic()
    view = api.wait_state(run_id, {"completed", "aborted", "failed", "interrupted"}, timeout_s=90.0)
    failed_after_s = time.monotonic() - started
    print(f"disk full: run {view['state']} after {failed_after_s:.1f} s: {view['reason']}")

    # the run failed, naming the store and the errno text
    assert view["state"] == "failed", view
    assert view["reason"].startswith("disk full writing "), view["reason"]
    assert "No space left on device" in view["reason"], view["reason"]
    assert str(runs_dir / run_id) in view["reason"]

    # the rig is safe: actuator not moving (not RUNNING), amplifier discharged to 0 V
    sim = service.sim
    api.wait(lambda: abs(sim.truth()["amplifier_voltage_v"]) < 1.0, timeout_s=5.0, what="amplifier at 0 V")
    assert sim.truth()["rig_state"] != 2, sim.truth()  # 2 = RUNNING: the sine was stopped
    api.wait(lambda: abs(sim.truth()["velocity_m_s"]) < 0.005, timeout_s=5.0, what="actuator at rest")
    assert "disk full" in service.rig.safe_state_reason

    # the fault is kept: a STORAGE_WRITE fault event of the run, with the reason
    faults = [data for event, data in events.drain() if event == "fault" and data.get("run_id") == run_id]
    assert any(f["code"] == "STORAGE_WRITE" and "No space left on device" in f["reason"] for f in faults), faults

    # every segment written before the disk filled opens and holds exactly the samples flushed
    directory = runs_dir / run_id
    writer = service.engine.get(run_id).capture.writer
    segments = sorted((directory / "samples").glob("segment-*.parquet"))
    assert segments, "nothing was flushed before the disk filled"
    tables = [pq.read_table(path) for path in segments]
    rows = sum(table.num_rows for table in tables)
    assert rows == writer.rows_written == view["samples"] > 0
    counters = np.concatenate([table.column("sample_counter").to_numpy() for table in tables])
    assert np.array_equal(unwrapped(counters), np.arange(rows)), "a flushed sample is missing"
    assert not list((directory / "samples").glob("*.tmp")), "a partial segment was left on the full disk"
    capture = service.engine.get(run_id).capture
    assert rows + writer.rows_pending == capture.samples_recorded  # none lost: on disk or still in memory
    print(f"segments: {len(segments)}, samples on disk {rows}, not written {writer.rows_pending}")

    # run.json (last version written) parses; the CAN log opens up to its last flush
    assert json.loads((directory / "run.json").read_text())["start"]["run_id"] == run_id
    frames = list(can.LogReader(str(directory / "can.blf")))
    row = service.db.get_run(run_id)
    assert len(frames) >= row["can_log_frames_flushed"] > 0
    print(f"CAN log: {len(frames)} frames readable, {row['can_log_frames_flushed']} reported flushed")

    # the service keeps serving ...
    assert api.get(f"/runs/{run_id}").status_code == 200
    status = api.get("/rig/status")
    assert status.status_code == 200 and status.json()["active_run_id"] is None
    assert abs(status.json()["measured_voltage_v"] or 0.0) < 1.0
    # ... and records the next run once the disk has space again
    grow_tmpfs(runs_dir, "64m")
    api.post("/rig/reset")
    short = short_sequence(steps=1, cycles=2, sample_rate_hz=500.0)
    next_id = api.post("/runs", json={"sequence": short}).json()["id"]
    done = api.wait_state(next_id, {"completed", "aborted", "failed", "interrupted"}, timeout_s=60.0)
    assert done["state"] == "completed", done["reason"]
    assert done["samples"] == 2 * 500 / 2.0 == pq.read_table(runs_dir / next_id / "samples").num_rows


def test_database_on_the_full_disk_too_the_run_still_goes_safe_and_the_failure_is_logged(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """The whole data dir (SQLite included) on the small filesystem: the DB cannot record the failure,
    but the rig is put safe and the failure is in the service log."""
    from fastapi.testclient import TestClient
    from pzdrig.service.api.app import create_app
    from pzdrig.service.runtime import Service
    from pzdrig.service.settings import Settings

    with small_tmpfs(tmp_path / "data", SMALL_FS_SIZE) as data_dir:
        service = Service.build(Settings(data_dir=data_dir, sim=True, flush_period_s=0.25))
        tokens = {role: service.db.add_user(f"user-{role}", role) for role in ROLES}
        with TestClient(create_app(service)) as client:
            api = Api(client, tokens, service)
            sequence = short_sequence(steps=1, frequency_hz=2.0, cycles=240, sample_rate_hz=1000.0,
                                      first_voltage_v=VOLTAGE_V)
            run_id = api.post("/runs", json={"sequence": sequence}).json()["id"]
            api.wait(lambda: service.engine.active_run_id == run_id, timeout_s=20.0, what="the run to start")
            api.wait(lambda: service.engine.active_run_id is None, timeout_s=90.0, what="the run to end")
            sim = service.sim
            api.wait(lambda: abs(sim.truth()["amplifier_voltage_v"]) < 1.0, timeout_s=5.0, what="amplifier 0 V")
            api.wait(lambda: sim.truth()["rig_state"] != 2 and abs(sim.truth()["velocity_m_s"]) < 0.005,
                     timeout_s=5.0, what="actuator at rest")
            assert service.engine.get(run_id).machine.state.value == "failed"
            logged = "\n".join(f"{record.getMessage()} {logging.Formatter().formatException(record.exc_info)}"
                               if record.exc_info else record.getMessage()
                               for record in caplog.records if record.levelname == "ERROR")
            row = service.db.get_run(run_id)  # a rig fault (load) is recorded there, the disk had room for it
            assert f"run {run_id} failed" in logged, (row["state"], row["reason"], logged)
            assert "No space left on device" in logged or "database or disk is full" in logged, logged
            print(f"DB row: {service.db.get_run(run_id)['state']!r}; log:\n{logged[-600:]}")
            view = api.get(f"/runs/{run_id}").json()  # the run's view tells the end the row may have missed
            assert view["state"] == "failed", view
            if service.db.get_run(run_id)["state"] != "failed":
                assert view["reason"].startswith("database write failed: "), view["reason"]
            assert api.get("/rig/status").status_code == 200
