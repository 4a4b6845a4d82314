"""SQLite metadata store (WAL mode): dampers, sequences, runs, steps, users, tokens, audit, jobs.

Writes go through one connection behind a lock and commit at once; reads use one connection per
thread (WAL: readers do not block on the writer). Durability: ``journal_mode=WAL`` with
``synchronous=FULL``: every commit fsyncs the WAL before it returns, so an acknowledged change (a run's
state, a user, an audit row) survives a kill -9 *and* a power cut (NORMAL would survive a kill -9 but
could roll the last commits back after a power cut). The cost is one fsync per commit; the busiest
writer is a run's progress update (every 0.25 s).
"""

from __future__ import annotations

import hashlib
import json
import secrets
import sqlite3
import threading
import time
from pathlib import Path
from typing import Any

ROLES = ("viewer", "operator", "engineer", "admin")

SCHEMA = """
CREATE TABLE IF NOT EXISTS users (
    id INTEGER PRIMARY KEY, name TEXT UNIQUE NOT NULL, role TEXT NOT NULL, created_at REAL NOT NULL);
CREATE TABLE IF NOT EXISTS tokens (
    id INTEGER PRIMARY KEY, user_id INTEGER NOT NULL REFERENCES users(id),
    token_sha256 TEXT UNIQUE NOT NULL, created_at REAL NOT NULL, revoked INTEGER NOT NULL DEFAULT 0,
    expires_at REAL, revoked_at REAL, revoked_by TEXT);
CREATE TABLE IF NOT EXISTS dampers (
    id TEXT PRIMARY KEY, name TEXT NOT NULL, note TEXT NOT NULL DEFAULT '', created_at REAL NOT NULL);
CREATE TABLE IF NOT EXISTS sequences (
    id INTEGER PRIMARY KEY, name TEXT NOT NULL, body TEXT NOT NULL, created_by TEXT,
    created_at REAL NOT NULL);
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
CREATE TABLE IF NOT EXISTS audit (
    id INTEGER PRIMARY KEY, time_s REAL NOT NULL, user_name TEXT, role TEXT, method TEXT NOT NULL,
    path TEXT NOT NULL, status INTEGER NOT NULL, detail TEXT NOT NULL DEFAULT '',
    request TEXT NOT NULL DEFAULT '');
CREATE TABLE IF NOT EXISTS identifications (
    id TEXT PRIMARY KEY, damper_id TEXT, state TEXT NOT NULL, progress REAL NOT NULL DEFAULT 0,
    request TEXT NOT NULL, result TEXT, controller_export TEXT, error TEXT NOT NULL DEFAULT '',
    created_by TEXT, created_at REAL NOT NULL, finished_at REAL, accepted_by TEXT, accepted_at REAL);
"""
# columns added after a table was first created: (table, column, SQL type); added on open if missing
MIGRATIONS = (("identifications", "accepted_by", "TEXT"), ("identifications", "accepted_at", "REAL"),
              ("tokens", "expires_at", "REAL"), ("tokens", "revoked_at", "REAL"), ("tokens", "revoked_by", "TEXT"),
              ("audit", "request", "TEXT NOT NULL DEFAULT ''"))

# a run's CAN log frames on disk (fsync'd) at the last progress update; ``samples`` = samples on disk
MIGRATIONS += (("runs", "can_log_frames_flushed", "INTEGER NOT NULL DEFAULT 0"),)

ACTIVE_RUN_STATES = ("arming", "running", "paused")


def hash_token(token: str) -> str:
    """Tokens are stored only as their SHA-256 hex digest."""
    return hashlib.sha256(token.encode()).hexdigest()


def token_active(record: dict[str, Any], now_s: float | None = None) -> bool:
    """A token row is active unless revoked or past its ``expires_at`` (Unix time, s)."""
    expires_at = record.get("expires_at")
    return not record.get("revoked") and (expires_at is None or expires_at > (now_s or time.time()))


class Database:
    """Thread-safe thin wrapper over one SQLite file in WAL mode."""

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

    def query_one(self, sql: str, params: tuple | dict = ()) -> dict[str, Any] | None:
        rows = self.query(sql, params)
        return rows[0] if rows else None

    # users and tokens -------------------------------------------------------------------------
    def add_user(self, name: str, role: str, expires_at: float | None = None) -> str:
        """Create a user with a fresh token (``expires_at``: Unix time s, None = never); return the
        token (shown once, stored hashed)."""
        if role not in ROLES:
            raise ValueError(f"role {role!r} is not one of {', '.join(ROLES)}")
        with self._lock:
            self._conn.execute("BEGIN IMMEDIATE")
            try:
                cur = self._conn.execute(
                    "INSERT INTO users (name, role, created_at) VALUES (?, ?, ?)", (name, role, time.time())
                )
                token = self._insert_token(cur.lastrowid, expires_at)[1]
                self._conn.execute("COMMIT")
            except Exception:
                self._conn.execute("ROLLBACK")
                raise
        return token

    def _insert_token(self, user_id: int, expires_at: float | None) -> tuple[int, str]:
        token = secrets.token_urlsafe(32)
        cur = self._conn.execute(
            "INSERT INTO tokens (user_id, token_sha256, created_at, expires_at) VALUES (?, ?, ?, ?)",
            (user_id, hash_token(token), time.time(), expires_at),
        )
        return int(cur.lastrowid), token

    def issue_token(self, user_name: str, expires_at: float | None = None) -> tuple[int, str] | None:
        """A new token for an existing user: (token id, token), or None if there is no such user."""
        with self._lock:
            row = self._conn.execute("SELECT id FROM users WHERE name = ?", (user_name,)).fetchone()
            return None if row is None else self._insert_token(row["id"], expires_at)

    def token_record(self, token: str) -> dict[str, Any] | None:
        """The token's row joined with its user (``token_id``, ``name``, ``role``, ``expires_at``,
        ``revoked_at``), active or not; None for an unknown token."""
        return self.query_one(
            "SELECT tokens.id AS token_id, users.id, users.name, users.role, tokens.expires_at, tokens.revoked, "
            "tokens.revoked_at FROM tokens JOIN users ON users.id = tokens.user_id WHERE tokens.token_sha256 = ?",
            (hash_token(token),),
        )

    def user_for_token(self, token: str) -> dict[str, Any] | None:
        """The user (``id``, ``name``, ``role``) of an active token (not revoked, not expired), else None."""
        record = self.token_record(token)
        if record is None or not token_active(record):
            return None
        return {"id": record["id"], "name": record["name"], "role": record["role"]}

    def token_is_active(self, token_id: int) -> bool:
        record = self.query_one("SELECT revoked, expires_at FROM tokens WHERE id = ?", (token_id,))
        return record is not None and token_active(record)

    def tokens(self, user_name: str | None = None) -> list[dict[str, Any]]:
        """Token metadata (never the token): id, user, created_at, expires_at, revoked_at, revoked_by."""
        sql = ("SELECT tokens.id, users.name AS user_name, tokens.created_at, tokens.expires_at, tokens.revoked, "
               "tokens.revoked_at, tokens.revoked_by FROM tokens JOIN users ON users.id = tokens.user_id")
        if user_name is None:
            return self.query(sql + " ORDER BY tokens.id")
        return self.query(sql + " WHERE users.name = ? ORDER BY tokens.id", (user_name,))

    def revoke_token(self, token_id: int, by: str | None = None) -> bool:
        """Revoke one token (effective for the next request); False if no such active token."""
        cur = self.execute("UPDATE tokens SET revoked = 1, revoked_at = ?, revoked_by = ? WHERE id = ? AND revoked = 0",
                           (time.time(), by, token_id))
        return cur.rowcount > 0

    def revoke_user_tokens(self, user_name: str, by: str | None = None) -> int:
        """Revoke every active (not revoked, not expired) token of a user; the number revoked."""
        now = time.time()
        cur = self.execute("UPDATE tokens SET revoked = 1, revoked_at = ?, revoked_by = ? WHERE revoked = 0 AND "
                           "(expires_at IS NULL OR expires_at > ?) AND user_id = (SELECT id FROM users WHERE name = ?)",
                           (now, by, now, user_name))
        return cur.rowcount

    def users(self) -> list[dict[str, Any]]:
        return self.query("SELECT id, name, role, created_at FROM users ORDER BY id")

    def user_count(self) -> int:
        return int(self.query_one("SELECT COUNT(*) AS n FROM users")["n"])

    # audit ------------------------------------------------------------------------------------
    def audit(self, user_name: str | None, role: str | None, method: str, path: str, status: int,
              detail: str = "", request: str = "") -> None:
        self.execute(
            "INSERT INTO audit (time_s, user_name, role, method, path, status, detail, request) "
            "VALUES (?,?,?,?,?,?,?,?)",
            (time.time(), user_name, role, method, path, status, detail, request),
        )

    def audit_entries(self, user_name: str | None = None, path_prefix: str | None = None,
                      since_s: float | None = None, limit: int = 200) -> list[dict[str, Any]]:
        """Newest first; filters: exact user, path prefix, time_s >= since_s (Unix time, s)."""
        where, params = [], []
        if user_name is not None:
            where.append("user_name = ?")
            params.append(user_name)
        if path_prefix is not None:
            where.append("substr(path, 1, ?) = ?")
            params += [len(path_prefix), path_prefix]
        if since_s is not None:
            where.append("time_s >= ?")
            params.append(since_s)
        clause = f" WHERE {' AND '.join(where)}" if where else ""
        return self.query(f"SELECT * FROM audit{clause} ORDER BY id DESC LIMIT ?", (*params, limit))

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
