"""kill -9 of a real ``pzdrig serve --sim`` at several points of a run; every store must open after it.

After the kill (no restart, no repair): the SQLite DB passes ``PRAGMA integrity_check``, every
segment opens with pyarrow and the segments hold at least the samples the DB reported on disk
(contiguous sample counters: nothing lost before the last flush), run.json parses, and the raw CAN
log opens with python-can's ``LogReader`` and yields at least the frames the DB reported flushed.
"""

from __future__ import annotations

import json
import os
import random
import sqlite3
import time
from pathlib import Path

import can
import httpx
import numpy as np
import pyarrow.parquet as pq
import pytest

from tests.service.conftest import short_sequence
from tests.service.live import ServeProcess, add_user

ACTIVE = ("queued", "arming", "running")
SEED = int(os.environ.get("PZDRIG_CRASH_SEED", time.time_ns() % 100_000))


def _segments(directory: Path) -> list[Path]:
    return sorted((directory / "samples").glob("segment-*.parquet"))


def _kill_point(server: ServeProcess, headers: dict, run_id: str, directory: Path, point: str,
                rng: random.Random) -> str:
    """Wait for ``point`` of the run, kill -9 the service; returns what was seen at the kill.

    A run that ends first (a loaded host can trip the rig's stale-feedback check) is killed all
    the same: its files must open too."""
    url = f"{server.url}/api/v1/runs/{run_id}"
    deadline = time.monotonic() + 30.0

    def state() -> str:
        assert time.monotonic() < deadline, f"{point} not reached within 30 s"
        return httpx.get(url, headers=headers).json()["state"]

    if point == "arming":  # the first state the run reaches after the queue
        while (seen := state()) == "queued":
            pass
    elif point == "right-after-flush":  # the moment a segment appears (a few flushes into the capture)
        wanted = rng.randint(2, 8)
        while len(_segments(directory)) < wanted and state() in ACTIVE:
            time.sleep(0.001)
        seen = f"{len(_segments(directory))} segment(s) on disk"
    else:  # mid-capture, at a random time
        while (seen := state()) in ("queued", "arming"):
            time.sleep(0.01)
        delay_s = rng.uniform(0.3, 3.0)
        time.sleep(delay_s)
        seen = f"{seen} + {delay_s:.2f} s"
    server.kill9()
    return seen


@pytest.mark.parametrize("point", ["arming", "right-after-flush", "mid-capture", "mid-capture-2"])
def test_kill9_leaves_every_store_readable(tmp_path: Path, point: str) -> None:
    rng = random.Random(f"{SEED}-{point}")
    config = tmp_path / "pzdrig.toml"
    config.write_text("")
    headers = {"Authorization": f"Bearer {add_user(tmp_path, 'op', 'operator')}"}
    server = ServeProcess(tmp_path, config, extra_env={"PZDRIG_SIM": "true"})
    try:
        sequence = short_sequence(steps=2, frequency_hz=2.0, cycles=40, sample_rate_hz=1000.0, amplitude_mm=10.0,
                                  first_voltage_v=50.0)
        response = httpx.post(f"{server.url}/api/v1/runs", headers=headers, json={"sequence": sequence})
        assert response.status_code == 202, response.text
        run_id = response.json()["id"]
        directory = tmp_path / "runs" / run_id
        seen = _kill_point(server, headers, run_id, directory, point, rng)
    finally:
        server.kill9()
    print(f"seed {SEED}: killed at {point} ({seen})")

    # SQLite: intact, and the run's row says what was on disk at its last progress update
    with sqlite3.connect(tmp_path / "pzdrig.sqlite3") as db:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        state, samples_db, frames_db = db.execute(
            "SELECT state, samples, can_log_frames_flushed FROM runs WHERE id = ?", (run_id,)).fetchone()
    print(f"run state in the DB: {state}")

    # segments: each opens; together at least the samples reported on disk, none missing between
    tables = [pq.read_table(path) for path in _segments(directory)]
    rows = sum(table.num_rows for table in tables)
    assert rows >= samples_db
    if tables:
        counters = np.concatenate([t.column("sample_counter").to_numpy() for t in tables]).astype(np.int64)
        steps = np.concatenate([t.column("step").to_numpy() for t in tables])
        for step in np.unique(steps):  # within a step's recording window the counters are consecutive
            assert np.all(np.diff(counters[steps == step]) % (1 << 16) == 1), f"a sample of step {step} is missing"

    # run.json parses (its start document is written as the run arms; always there once running)
    run_json = directory / "run.json"
    if run_json.exists() or state == "running":
        assert json.loads(run_json.read_text())["start"]["run_id"] == run_id

    # the CAN log opens and yields every frame reported flushed
    can_log = directory / "can.blf"
    if can_log.exists():
        frames = list(can.LogReader(str(can_log)))
        assert len(frames) >= frames_db
        print(f"segments {len(tables)}, samples {rows} (DB {samples_db}), CAN frames {len(frames)} (DB {frames_db})")
    else:
        assert frames_db == 0
