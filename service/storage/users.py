"""Users and their API tokens (stored only as SHA-256 hashes)."""

from __future__ import annotations

import hashlib
import secrets
import sqlite3
import time
from typing import Any

from pzdrig.service.storage.sql_access import AlreadyExists, SqlAccess

ROLES = ("viewer", "operator", "engineer", "admin")

SCHEMA = """
CREATE TABLE IF NOT EXISTS users (
    id INTEGER PRIMARY KEY, name TEXT UNIQUE NOT NULL, role TEXT NOT NULL, created_at REAL NOT NULL);
CREATE TABLE IF NOT EXISTS tokens (
    id INTEGER PRIMARY KEY, user_id INTEGER NOT NULL REFERENCES users(id),
    token_sha256 TEXT UNIQUE NOT NULL, created_at REAL NOT NULL, revoked INTEGER NOT NULL DEFAULT 0,
    expires_at REAL, revoked_at REAL, revoked_by TEXT);
"""
# columns added after the table was first created: (table, column, SQL type)
MIGRATIONS = (("tokens", "expires_at", "REAL"), ("tokens", "revoked_at", "REAL"), ("tokens", "revoked_by", "TEXT"))

TOKEN_COLUMNS = ("SELECT tokens.id, users.name AS user_name, tokens.created_at, tokens.expires_at, tokens.revoked, "
                 "tokens.revoked_at, tokens.revoked_by FROM tokens JOIN users ON users.id = tokens.user_id")


def hash_token(token: str) -> str:
    """Tokens are stored only as their SHA-256 hex digest."""
    return hashlib.sha256(token.encode()).hexdigest()


def token_active(record: dict[str, Any], now_s: float | None = None) -> bool:
    """A token row is active unless revoked or past its ``expires_at`` (Unix time, s)."""
    expires_at = record.get("expires_at")
    return not record.get("revoked") and (expires_at is None or expires_at > (now_s or time.time()))


def insert_token(conn: sqlite3.Connection, user_id: int, expires_at: float | None) -> tuple[int, str]:
    """A fresh token for ``user_id`` inside the caller's transaction: (token id, token)."""
    token = secrets.token_urlsafe(32)
    cur = conn.execute("INSERT INTO tokens (user_id, token_sha256, created_at, expires_at) VALUES (?, ?, ?, ?)",
                       (user_id, hash_token(token), time.time(), expires_at))
    return int(cur.lastrowid), token


class UserStore(SqlAccess):
    """``users`` and ``tokens``."""

    def add_user(self, name: str, role: str, expires_at: float | None = None) -> str:
        """Create a user with a fresh token (``expires_at``: Unix time s, None = never); return the
        token (shown once, stored hashed). AlreadyExists if the name is taken."""
        if role not in ROLES:
            raise ValueError(f"role {role!r} is not one of {', '.join(ROLES)}")
        try:
            with self.transaction() as conn:
                cur = conn.execute("INSERT INTO users (name, role, created_at) VALUES (?, ?, ?)",
                                   (name, role, time.time()))
                return insert_token(conn, cur.lastrowid, expires_at)[1]
        except sqlite3.IntegrityError as exc:
            raise AlreadyExists(f"user '{name}' already exists") from exc

    def issue_token(self, user_name: str, expires_at: float | None = None) -> tuple[int, str] | None:
        """A new token for an existing user: (token id, token), or None if there is no such user."""
        with self.transaction() as conn:
            row = conn.execute("SELECT id FROM users WHERE name = ?", (user_name,)).fetchone()
            return None if row is None else insert_token(conn, row["id"], expires_at)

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
        if user_name is None:
            return self.query(TOKEN_COLUMNS + " ORDER BY tokens.id")
        return self.query(TOKEN_COLUMNS + " WHERE users.name = ? ORDER BY tokens.id", (user_name,))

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

    def user_exists(self, name: str) -> bool:
        return self.query_one("SELECT 1 AS found FROM users WHERE name = ?", (name,)) is not None

    def user_count(self) -> int:
        return int(self.query_one("SELECT COUNT(*) AS n FROM users")["n"])
