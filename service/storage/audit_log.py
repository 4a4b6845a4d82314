"""The audit log: one row per state-changing API call (``service.api.audit`` writes them)."""

from __future__ import annotations

import time
from typing import Any

from pzdrig.service.storage.sql_access import SqlAccess

SCHEMA = """
CREATE TABLE IF NOT EXISTS audit (
    id INTEGER PRIMARY KEY, time_s REAL NOT NULL, user_name TEXT, role TEXT, method TEXT NOT NULL,
    path TEXT NOT NULL, status INTEGER NOT NULL, detail TEXT NOT NULL DEFAULT '',
    request TEXT NOT NULL DEFAULT '');
"""
MIGRATIONS = (("audit", "request", "TEXT NOT NULL DEFAULT ''"),)


class AuditStore(SqlAccess):
    """``audit``."""

    def add_audit_entry(self, user_name: str | None, role: str | None, method: str, path: str, status: int,
                        detail: str = "", request: str = "") -> None:
        """One call, stamped now (``request``: the JSON text of ``service.api.audit.request_record``)."""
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
