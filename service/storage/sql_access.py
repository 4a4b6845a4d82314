"""What every table store needs from the one database door (``service.storage.db.Database``).

The stores (``users``, ``audit_log``, ``catalog``, ``jobs``) are mixins of ``Database``: each holds the
SQL of its tables behind methods named for what they mean, and reaches SQLite only through these
methods, so the connection, its lock, WAL and the migrations stay in one place.
"""

from __future__ import annotations

import sqlite3
from abc import ABC, abstractmethod
from contextlib import AbstractContextManager
from typing import Any


class AlreadyExists(ValueError):
    """An insert would duplicate a unique key (a damper id, a user name); the message names it."""


class SqlAccess(ABC):
    """Writes (one connection behind a lock), reads (one connection per thread) and transactions."""

    @abstractmethod
    def execute(self, sql: str, params: tuple | dict = ()) -> sqlite3.Cursor:
        """One statement on the writer connection, committed at once."""

    @abstractmethod
    def query(self, sql: str, params: tuple | dict = ()) -> list[dict[str, Any]]:
        """Rows as dicts, read on this thread's own connection."""

    @abstractmethod
    def transaction(self) -> AbstractContextManager[sqlite3.Connection]:
        """``BEGIN IMMEDIATE`` on the writer connection (lock held); COMMIT on exit, ROLLBACK on error."""

    def query_one(self, sql: str, params: tuple | dict = ()) -> dict[str, Any] | None:
        rows = self.query(sql, params)
        return rows[0] if rows else None
