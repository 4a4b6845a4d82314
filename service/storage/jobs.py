"""Identification and validation jobs: their rows, life cycle and cancellation.

Life cycle (the job runner, ``service.jobs.runner``, drives it): ``queued -> running -> completed |
failed | cancelled``. Every change is one conditional UPDATE, so the database is the truth about a job:
a queued job cancelled before a worker takes it is never started, and a running one sees
``cancel_requested_at`` at its next progress report.
"""

from __future__ import annotations

import time
from typing import Any

from pzdrig.service.storage.sql_access import SqlAccess

SCHEMA = """
CREATE TABLE IF NOT EXISTS identifications (
    id TEXT PRIMARY KEY, damper_id TEXT, state TEXT NOT NULL, progress REAL NOT NULL DEFAULT 0,
    request TEXT NOT NULL, result TEXT, controller_export TEXT, error TEXT NOT NULL DEFAULT '',
    created_by TEXT, created_at REAL NOT NULL, finished_at REAL, accepted_by TEXT, accepted_at REAL,
    started_at REAL, cancel_requested_at REAL, cancel_requested_by TEXT);
CREATE TABLE IF NOT EXISTS validations (
    id TEXT PRIMARY KEY, identification_id TEXT NOT NULL, scenario TEXT NOT NULL, state TEXT NOT NULL,
    progress REAL NOT NULL DEFAULT 0, error TEXT NOT NULL DEFAULT '', created_by TEXT, created_at REAL NOT NULL,
    started_at REAL, finished_at REAL, cancel_requested_at REAL, cancel_requested_by TEXT);
"""
MIGRATIONS = (("identifications", "accepted_by", "TEXT"), ("identifications", "accepted_at", "REAL"),
              ("identifications", "started_at", "REAL"), ("identifications", "cancel_requested_at", "REAL"),
              ("identifications", "cancel_requested_by", "TEXT"))

JOB_TABLES = {"identification": "identifications", "validation": "validations"}
RESULT_COLUMNS = {"identification": ("result", "controller_export"), "validation": ()}
JOB_STATES = ("queued", "running", "completed", "failed", "cancelled")
FINAL_STATES = ("completed", "failed", "cancelled")


def table_of(kind: str) -> str:
    """The table of a job kind ("identification" or "validation"); ValueError otherwise."""
    if kind not in JOB_TABLES:
        raise ValueError(f"job kind {kind!r} is not one of {', '.join(JOB_TABLES)}")
    return JOB_TABLES[kind]


class JobStore(SqlAccess):
    """``identifications`` and ``validations``."""

    # identifications -------------------------------------------------------------------------
    def add_identification(self, job_id: str, damper_id: str | None, request_json: str,
                           created_by: str | None) -> None:
        """A queued identification (``request_json``: the request as stored and shown)."""
        self.execute("INSERT INTO identifications (id, damper_id, state, request, created_by, created_at) "
                     "VALUES (?,?,?,?,?,?)", (job_id, damper_id, "queued", request_json, created_by, time.time()))

    def identifications(self) -> list[dict[str, Any]]:
        """Every identification, newest first."""
        return self.query("SELECT * FROM identifications ORDER BY created_at DESC")

    def identification(self, job_id: str) -> dict[str, Any] | None:
        return self.query_one("SELECT * FROM identifications WHERE id = ?", (job_id,))

    def accept_identification(self, job_id: str, accepted_by: str) -> float:
        """Mark the job accepted now (again: it becomes the current one); the time (Unix s)."""
        accepted_at = time.time()
        self.execute("UPDATE identifications SET accepted_by = ?, accepted_at = ? WHERE id = ?",
                     (accepted_by, accepted_at, job_id))
        return accepted_at

    def accepted_identification(self, damper_id: str) -> dict[str, Any] | None:
        """The damper's most recently accepted completed identification with a controller export."""
        return self.query_one(
            "SELECT id, controller_export, accepted_by, accepted_at FROM identifications WHERE damper_id = ? "
            "AND state = 'completed' AND accepted_at IS NOT NULL AND controller_export IS NOT NULL "
            "ORDER BY accepted_at DESC LIMIT 1", (damper_id,))

    def completed_identification_count(self, damper_id: str) -> int:
        row = self.query_one("SELECT COUNT(*) AS n FROM identifications WHERE damper_id = ? AND state = 'completed'",
                             (damper_id,))
        return int(row["n"]) if row else 0

    # validations -----------------------------------------------------------------------------
    def add_validation(self, job_id: str, identification_id: str, scenario: str, created_by: str | None) -> None:
        self.execute("INSERT INTO validations (id, identification_id, scenario, state, created_by, created_at) "
                     "VALUES (?,?,?,?,?,?)", (job_id, identification_id, scenario, "queued", created_by, time.time()))

    def validation(self, job_id: str) -> dict[str, Any] | None:
        return self.query_one("SELECT * FROM validations WHERE id = ?", (job_id,))

    # the life cycle of either kind -----------------------------------------------------------
    def job(self, kind: str, job_id: str) -> dict[str, Any] | None:
        return self.query_one(f"SELECT * FROM {table_of(kind)} WHERE id = ?", (job_id,))

    def start_job(self, kind: str, job_id: str) -> bool:
        """queued -> running, stamped ``started_at``; False if the job is no longer queued (cancelled)."""
        cur = self.execute(f"UPDATE {table_of(kind)} SET state = 'running', started_at = ? "
                           "WHERE id = ? AND state = 'queued'", (time.time(), job_id))
        return cur.rowcount > 0

    def set_job_progress(self, kind: str, job_id: str, fraction: float) -> None:
        """Progress of a running job, 0..1."""
        self.execute(f"UPDATE {table_of(kind)} SET progress = ? WHERE id = ? AND state = 'running'",
                     (float(fraction), job_id))

    def job_cancel_requested(self, kind: str, job_id: str) -> bool:
        row = self.query_one(f"SELECT cancel_requested_at FROM {table_of(kind)} WHERE id = ?", (job_id,))
        return row is not None and row["cancel_requested_at"] is not None

    def request_job_cancel(self, kind: str, job_id: str, by: str | None) -> str | None:
        """Cancel a job: a queued one is ``cancelled`` at once, a running one is flagged (its worker stops it
        at its next progress report), a finished one is left alone. The state it was found in; None for an
        unknown job."""
        table, now = table_of(kind), time.time()
        with self.transaction() as conn:
            row = conn.execute(f"SELECT state FROM {table} WHERE id = ?", (job_id,)).fetchone()
            if row is None:
                return None
            if row["state"] == "queued":
                conn.execute(f"UPDATE {table} SET state = 'cancelled', error = ?, finished_at = ?, "
                             "cancel_requested_at = ?, cancel_requested_by = ? WHERE id = ?",
                             (f"cancelled by {by} before it started", now, now, by, job_id))
            if row["state"] == "running":
                conn.execute(f"UPDATE {table} SET cancel_requested_at = COALESCE(cancel_requested_at, ?), "
                             "cancel_requested_by = COALESCE(cancel_requested_by, ?) WHERE id = ?", (now, by, job_id))
            return str(row["state"])

    def finish_job(self, kind: str, job_id: str, state: str, error: str = "", **results: str | None) -> bool:
        """running -> ``state`` (completed, failed or cancelled), stamped ``finished_at``; ``results``: the
        kind's result columns (identification: result, controller_export; JSON text). False if not running."""
        if state not in FINAL_STATES:
            raise ValueError(f"state {state!r} is not one of {', '.join(FINAL_STATES)}")
        unknown = set(results) - set(RESULT_COLUMNS[kind])
        if unknown:
            raise ValueError(f"{kind} jobs have no result column {sorted(unknown)}")
        fields: dict[str, Any] = {"state": state, "error": error, "finished_at": time.time(), **results}
        if state == "completed":
            fields["progress"] = 1.0
        assignments = ", ".join(f"{name} = :{name}" for name in fields)
        cur = self.execute(f"UPDATE {table_of(kind)} SET {assignments} WHERE id = :job_id AND state = 'running'",
                           {**fields, "job_id": job_id})
        return cur.rowcount > 0

    def fail_unfinished_jobs(self, reason: str) -> list[str]:
        """Jobs left queued or running (a crash, or a stop that did not wait for them) become ``failed`` with
        ``reason``; their ids."""
        ids: list[str] = []
        now = time.time()
        with self.transaction() as conn:
            for table in JOB_TABLES.values():
                rows = conn.execute(f"SELECT id FROM {table} WHERE state IN ('queued', 'running')").fetchall()
                conn.execute(f"UPDATE {table} SET state = 'failed', error = ?, finished_at = ? "
                             "WHERE state IN ('queued', 'running')", (reason, now))
                ids += [row["id"] for row in rows]
        return ids
