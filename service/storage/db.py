"""SQLite metadata store (WAL mode): the one door to the database.

``Database`` owns the connection, its lock, WAL, the schema and the migrations, and composes the table
stores, each a module holding the SQL of its tables behind methods named for what they mean:
``users`` (users, tokens), ``audit_log`` (audit), ``catalog`` (dampers, sequences), ``jobs``
(identifications, validations); runs and steps are here. No SQL lives outside ``service/storage/``.

Writes go through one connection behind a lock and commit at once; reads use one connection per
thread (WAL: readers do not block on the writer). Durability: ``journal_mode=WAL`` with
``synchronous=FULL``: every commit fsyncs the WAL before it returns, so an acknowledged change (a run's
state, a user, an audit row) survives a kill -9 *and* a power cut (NORMAL would survive a kill -9 but
could roll the last commits back after a power cut). The cost is one fsync per commit; the busiest
writer is a run's progress update (every 0.25 s).
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from pzdrig.service.storage import audit_log, catalog, jobs, users
from pzdrig.service.storage.audit_log import AuditStore
from pzdrig.service.storage.catalog import CatalogStore
from pzdrig.service.storage.jobs import JobStore
from pzdrig.service.storage.users import ROLES, UserStore, hash_token, token_active

__all__ = ["ACTIVE_RUN_STATES", "ROLES", "Database", "hash_token", "token_active"]

RUNS_SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    id TEXT PRIMARY KEY, sequence TEXT NOT NULL, damper_id TEXT, operator TEXT, state TEXT NOT NULL,
    reason TEXT NOT NULL DEFAULT '', step_index INTEGER, steps_total INTEGER NOT NULL,
    progress REAL NOT NULL DEFAULT 0, samples INTEGER NOT NULL DEFAULT 0, source_run_id TEXT,
    created_at REAL NOT NULL, started_at REAL, stopped_at REAL);
CREATE TABLE IF NOT EXISTS steps (
    run_id TEXT NOT NULL REFERENCES runs(id), step_index INTEGER NOT NULL, voltage_v REAL NOT NULL,
    frequency_hz REAL NOT NULL, amplitude_mm REAL NOT NULL, offset_mm REAL NOT NULL,
    cycles INTEGER NOT NULL, state TEXT NOT NULL, samples INTEGER NOT NULL DEFAULT 0,
    start_time_s REAL, stop_time_s REAL, damper_temperature_start_c REAL,
    damper_temperature_end_c REAL, PRIMARY KEY (run_id, step_index));
"""
STORES = (users, audit_log, catalog, jobs)
SCHEMA = "".join(store.SCHEMA for store in STORES) + RUNS_SCHEMA
# columns added after a table was first created: (table, column, SQL type); added on open if missing
MIGRATIONS = tuple(m for store in STORES for m in store.MIGRATIONS)

# a run's CAN log frames on disk (fsync'd) at the last progress update; ``samples`` = samples on disk
MIGRATIONS += (("runs", "can_log_frames_flushed", "INTEGER NOT NULL DEFAULT 0"),)

ACTIVE_RUN_STATES = ("arming", "running", "paused")


class Database(UserStore, AuditStore, CatalogStore, JobStore):
    """Thread-safe thin wrapper over one SQLite file in WAL mode, with every table store's methods."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._lock = threading.RLock()
        self._readers = threading.local()
        self._conn = sqlite3.connect(str(path), check_same_thread=False, isolation_level=None)
        self._conn.row_factory = sqlite3.Row
        self._conn.execute("PRAGMA journal_mode=WAL")
        self._conn.execute("PRAGMA synchronous=FULL")
        self._conn.execute("PRAGMA foreign_keys=ON")
        self._conn.executescript(SCHEMA)
        self._migrate()

    def _migrate(self) -> None:
        with self._lock:
            for table, column, sql_type in MIGRATIONS:
                columns = {row["name"] for row in self._conn.execute(f"PRAGMA table_info({table})")}
                if column not in columns:
                    self._conn.execute(f"ALTER TABLE {table} ADD COLUMN {column} {sql_type}")

    def close(self) -> None:
        with self._lock:
            self._conn.close()

    def execute(self, sql: str, params: tuple | dict = ()) -> sqlite3.Cursor:
        with self._lock:
            return self._conn.execute(sql, params)

    def query(self, sql: str, params: tuple | dict = ()) -> list[dict[str, Any]]:
        """Read on this thread's own connection: WAL readers never wait for the writer."""
        conn = getattr(self._readers, "conn", None)
        if conn is None:
            conn = sqlite3.connect(str(self.path), check_same_thread=True, isolation_level=None)
            conn.row_factory = sqlite3.Row
            self._readers.conn = conn
        return [dict(row) for row in conn.execute(sql, params).fetchall()]

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """``BEGIN IMMEDIATE`` on the writer connection with the lock held; COMMIT, or ROLLBACK on error."""
        with self._lock:
            self._conn.execute("BEGIN IMMEDIATE")
            try:
                yield self._conn
            except BaseException:
                self._conn.execute("ROLLBACK")
                raise
            self._conn.execute("COMMIT")

    # runs -------------------------------------------------------------------------------------
    def insert_run(self, run_id: str, sequence: dict, operator: str | None, steps_total: int,
                   source_run_id: str | None = None, state: str = "queued") -> None:
        self.execute(
            "INSERT INTO runs (id, sequence, damper_id, operator, state, steps_total, source_run_id, created_at) "
            "VALUES (?,?,?,?,?,?,?,?)",
            (run_id, json.dumps(sequence), sequence.get("damper_id"), operator, state, steps_total,
             source_run_id, time.time()),
        )

    def update_run(self, run_id: str, **fields: Any) -> None:
        if not fields:
            return
        assignments = ", ".join(f"{name} = :{name}" for name in fields)
        self.execute(f"UPDATE runs SET {assignments} WHERE id = :run_id", {**fields, "run_id": run_id})

    def get_run(self, run_id: str) -> dict[str, Any] | None:
        row = self.query_one("SELECT * FROM runs WHERE id = ?", (run_id,))
        if row:
            row["sequence"] = json.loads(row["sequence"])
        return row

    def list_runs(self, limit: int = 100) -> list[dict[str, Any]]:
        rows = self.query("SELECT * FROM runs ORDER BY created_at DESC LIMIT ?", (limit,))
        for row in rows:
            row["sequence"] = json.loads(row["sequence"])
        return rows

    def upsert_step(self, run_id: str, step: dict[str, Any]) -> None:
        columns = ("run_id", "step_index", "voltage_v", "frequency_hz", "amplitude_mm", "offset_mm", "cycles",
                   "state", "samples", "start_time_s", "stop_time_s", "damper_temperature_start_c",
                   "damper_temperature_end_c")
        values = {name: step.get(name) for name in columns}
        values["run_id"] = run_id
        self.execute(
            f"INSERT OR REPLACE INTO steps ({', '.join(columns)}) VALUES ({', '.join(':' + c for c in columns)})",
            values,
        )

    def steps(self, run_id: str) -> list[dict[str, Any]]:
        return self.query("SELECT * FROM steps WHERE run_id = ? ORDER BY step_index", (run_id,))

    def mark_active_runs_interrupted(self) -> list[str]:
        """At start-up: runs left arming/running/paused by a crash become ``interrupted``."""
        placeholders = ",".join("?" * len(ACTIVE_RUN_STATES))
        rows = self.query(f"SELECT id FROM runs WHERE state IN ({placeholders})", ACTIVE_RUN_STATES)
        for row in rows:
            self.update_run(row["id"], state="interrupted", reason="service stopped during the run",
                            stopped_at=time.time())
        return [row["id"] for row in rows]

    def mark_queued_runs_interrupted(self, reason: str, stopped_at: float) -> list[str]:
        """At start-up: runs still ``queued`` by a stopped service become ``interrupted`` (``reason``)."""
        rows = self.query("SELECT id FROM runs WHERE state = 'queued'")
        for row in rows:
            self.update_run(row["id"], state="interrupted", reason=reason, stopped_at=stopped_at)
        return [row["id"] for row in rows]
