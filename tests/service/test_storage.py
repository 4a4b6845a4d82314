"""SQLite store, Parquet segments and run.json: real files, crash safety."""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from pzdrig.service.storage.db import Database, hash_token
from pzdrig.service.storage.run_store import RunJsonWriter, mark_interrupted, read_run_json, read_run_samples
from pzdrig.service.storage.segments import SAMPLE_COLUMNS, SegmentWriter, read_samples, segment_paths


def _row(i: int, step: int = 0) -> tuple:
    return (i / 1000.0, i % 65536, 0.001 * i, 0.01, 100.0 + i, 50.0, 25.0, step, 49.5, 0.01, 0.001 * i, 50.0)


def test_database_wal_tokens_hashed_and_audit(tmp_path: Path) -> None:
    db = Database(tmp_path / "pzdrig.sqlite3")
    assert db.query_one("PRAGMA journal_mode")["journal_mode"] == "wal"
    token = db.add_user("alice", "operator")
    stored = db.query_one("SELECT token_sha256 FROM tokens")["token_sha256"]
    assert stored == hash_token(token) and token not in stored
    assert db.user_for_token(token) == {"id": 1, "name": "alice", "role": "operator"}
    assert db.user_for_token(token + "x") is None
    with pytest.raises(ValueError, match="role 'root' is not one of viewer, operator, engineer, admin"):
        db.add_user("mallory", "root")
    db.add_audit_entry("alice", "operator", "POST", "/api/v1/runs", 202, "run x")
    assert db.query_one("SELECT * FROM audit")["path"] == "/api/v1/runs"


def test_active_runs_become_interrupted(tmp_path: Path) -> None:
    db = Database(tmp_path / "db.sqlite3")
    for run_id, state in (("a", "running"), ("b", "paused"), ("c", "arming"), ("d", "completed")):
        db.insert_run(run_id, {"name": run_id}, "op", 1, state=state)
    assert sorted(db.mark_active_runs_interrupted()) == ["a", "b", "c"]
    states = {row["id"]: row["state"] for row in db.list_runs()}
    assert states == {"a": "interrupted", "b": "interrupted", "c": "interrupted", "d": "completed"}


def test_segments_append_only_and_readable(tmp_path: Path) -> None:
    writer = SegmentWriter(tmp_path / "samples", flush_period_s=1.0)
    for i in range(1500):
        writer.append(_row(i))
    first = writer.flush()
    for i in range(1500, 2000):
        writer.append(_row(i, step=1))
    writer.close()
    paths = segment_paths(tmp_path / "samples")
    assert [p.name for p in paths] == ["segment-00000.parquet", "segment-00001.parquet"]
    assert first == paths[0]
    table = read_samples(tmp_path / "samples")
    assert table.column_names == list(SAMPLE_COLUMNS)
    assert table.num_rows == 2000 == writer.rows_written
    assert table.column("sample_counter").to_pylist()[:3] == [0, 1, 2]
    assert set(table.column("step").to_pylist()) == {0, 1}
    assert pq.read_table(paths[0]).num_rows == 1500


def test_flush_period_limit_is_enforced(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"flush_period_s=2.0 must be in \(0, 1\] s"):
        SegmentWriter(tmp_path, flush_period_s=2.0)


def _writer_process(samples_dir: str, ready: multiprocessing.Event) -> None:
    writer = SegmentWriter(Path(samples_dir), flush_period_s=0.2)
    i = 0
    while True:
        writer.append(_row(i))
        i += 1
        if i == 2000:
            ready.set()
        time.sleep(0.0005)


def test_crash_loses_at_most_one_flush_period(tmp_path: Path) -> None:
    """kill -9 a writing process: every segment on disk is complete, data up to the last flush."""
    ctx = multiprocessing.get_context("fork")
    ready = ctx.Event()
    process = ctx.Process(target=_writer_process, args=(str(tmp_path / "samples"), ready))
    process.start()
    assert ready.wait(20)
    time.sleep(1.0)
    os.kill(process.pid, signal.SIGKILL)
    process.join()
    table = read_samples(tmp_path / "samples")
    counters = table.column("sample_counter").to_pylist()
    assert len(counters) >= 2000
    assert counters == list(range(len(counters)))  # complete, in order, no gap


def test_run_json_documents_and_interrupted_stop(tmp_path: Path) -> None:
    writer = RunJsonWriter(tmp_path)
    writer("start", {"uid": "u1", "time": 1.0, "run_id": "r"})
    writer("descriptor", {"uid": "d1", "data_keys": {}})
    writer("step", {"index": 1, "voltage_v": 10.0})
    writer("step", {"index": 0, "voltage_v": -20.0})
    writer("step", {"index": 0, "voltage_v": -20.0, "samples": 5})
    payload = read_run_json(tmp_path)
    assert [s["index"] for s in payload["steps"]] == [0, 1] and payload["steps"][0]["samples"] == 5
    assert payload["stop"] is None
    mark_interrupted(tmp_path, "service stopped during the run", 2.0)
    stop = json.loads((tmp_path / "run.json").read_text())["stop"]
    assert stop["exit_status"] == "interrupted" and stop["run_start"] == "u1"
    assert read_run_samples(tmp_path).num_rows == 0


def test_database_from_before_acceptance_gets_the_accept_columns(tmp_path: Path) -> None:
    import sqlite3

    path = tmp_path / "old.sqlite3"
    old = sqlite3.connect(str(path))
    old.execute("CREATE TABLE identifications (id TEXT PRIMARY KEY, damper_id TEXT, state TEXT NOT NULL, "
                "progress REAL NOT NULL DEFAULT 0, request TEXT NOT NULL, result TEXT, controller_export TEXT, "
                "error TEXT NOT NULL DEFAULT '', created_by TEXT, created_at REAL NOT NULL, finished_at REAL)")
    old.execute("INSERT INTO identifications (id, damper_id, state, request, created_at) "
                "VALUES ('ident-old', 'pzd-1', 'completed', '{}', 1.0)")
    old.commit()
    old.close()
    db = Database(path)
    row = db.query_one("SELECT * FROM identifications WHERE id = 'ident-old'")
    assert row is not None and row["accepted_by"] is None and row["accepted_at"] is None
    assert row["started_at"] is None and row["cancel_requested_at"] is None  # the job runner's columns
    assert db.validation("none") is None  # the validations table is created
    db.close()
    Database(path).close()  # opening again is a no-op


def test_job_life_cycle_and_cancellation_in_the_database(tmp_path: Path) -> None:
    db = Database(tmp_path / "jobs.sqlite3")
    for job_id in ("a", "b", "c"):
        db.add_identification(job_id, "pzd-1", "{}", "eve")
    assert db.start_job("identification", "a") and not db.start_job("identification", "a")  # only from queued
    db.set_job_progress("identification", "a", 0.25)
    assert db.request_job_cancel("identification", "b", "eve") == "queued"  # found queued: cancelled now
    assert not db.start_job("identification", "b")  # a worker taking it later does not start it
    assert db.identification("b")["state"] == "cancelled" and db.identification("b")["started_at"] is None
    assert not db.job_cancel_requested("identification", "a")
    assert db.request_job_cancel("identification", "a", "eve") == "running"  # flagged, still running
    assert db.job_cancel_requested("identification", "a") and db.identification("a")["state"] == "running"
    assert db.finish_job("identification", "a", "cancelled", "cancelled by eve while running")
    assert not db.finish_job("identification", "a", "completed")  # only from running
    row = db.identification("a")
    assert (row["state"], row["progress"], row["cancel_requested_by"]) == ("cancelled", 0.25, "eve")
    assert db.request_job_cancel("identification", "a", "eve") == "cancelled"  # finished: left alone
    assert db.request_job_cancel("identification", "nope", "eve") is None
    with pytest.raises(ValueError, match="no result column"):
        db.finish_job("validation", "x", "completed", result="{}")
    with pytest.raises(ValueError, match="job kind 'run' is not one of identification, validation"):
        db.job("run", "a")
    db.add_validation("v", "a", "seed-fig6", "eve")
    assert db.start_job("validation", "v")
    assert sorted(db.fail_unfinished_jobs("service stopped before the job finished")) == ["c", "v"]
    assert [db.job(kind, i)["state"] for kind, i in (("identification", "c"), ("validation", "v"))] == [
        "failed", "failed"]
    assert db.identification("c")["error"] == "service stopped before the job finished"
    db.close()
