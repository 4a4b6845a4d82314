"""Dampers and stored sequences."""

from __future__ import annotations

import sqlite3
import time
from typing import Any

from pzdrig.service.storage.sql_access import AlreadyExists, SqlAccess

SCHEMA = """
CREATE TABLE IF NOT EXISTS dampers (
    id TEXT PRIMARY KEY, name TEXT NOT NULL, note TEXT NOT NULL DEFAULT '', created_at REAL NOT NULL);
CREATE TABLE IF NOT EXISTS sequences (
    id INTEGER PRIMARY KEY, name TEXT NOT NULL, body TEXT NOT NULL, created_by TEXT,
    created_at REAL NOT NULL);
"""
MIGRATIONS: tuple[tuple[str, str, str], ...] = ()


class CatalogStore(SqlAccess):
    """``dampers`` and ``sequences`` (a sequence's ``body`` is its JSON text)."""

    def dampers(self) -> list[dict[str, Any]]:
        return self.query("SELECT * FROM dampers ORDER BY id")

    def damper(self, damper_id: str) -> dict[str, Any] | None:
        return self.query_one("SELECT * FROM dampers WHERE id = ?", (damper_id,))

    def add_damper(self, damper_id: str, name: str, note: str = "") -> dict[str, Any]:
        """The new damper's row; AlreadyExists if the id is taken."""
        try:
            self.execute("INSERT INTO dampers (id, name, note, created_at) VALUES (?,?,?,?)",
                         (damper_id, name, note, time.time()))
        except sqlite3.IntegrityError as exc:
            raise AlreadyExists(f"damper id '{damper_id}' already exists") from exc
        return self.damper(damper_id)

    def runs_of_damper(self, damper_id: str) -> list[str]:
        """Ids of the damper's runs, oldest first."""
        return [row["id"] for row in self.query("SELECT id FROM runs WHERE damper_id = ? ORDER BY created_at",
                                                (damper_id,))]

    def sequences(self) -> list[dict[str, Any]]:
        return self.query("SELECT * FROM sequences ORDER BY id")

    def sequence(self, sequence_id: int) -> dict[str, Any] | None:
        return self.query_one("SELECT * FROM sequences WHERE id = ?", (sequence_id,))

    def add_sequence(self, name: str, body_json: str, created_by: str | None) -> int:
        """Store a sequence (``body_json``: its JSON text); the new id."""
        cursor = self.execute("INSERT INTO sequences (name, body, created_by, created_at) VALUES (?,?,?,?)",
                              (name, body_json, created_by, time.time()))
        return int(cursor.lastrowid)
