"""Tokens (admin): list a user's tokens, issue a new one, revoke one or all of a user's.

A revocation takes effect with the next request that presents the token (every request looks its
token up; an open event stream is closed within ``routes_events.TOKEN_CHECK_S``).
"""

from __future__ import annotations

import time
from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, HTTPException, Path, Request
from pzdrig.service.api import auth
from pzdrig.service.api.deps import DatabaseDep
from pzdrig.service.api.models import TokenIn
from pzdrig.service.storage.db import Database
from pzdrig.service.storage.users import token_active

router = APIRouter(tags=["users"])
USER_NAME_PATTERN = r"^[A-Za-z0-9_.@-]+$"
UserName = Annotated[str, Path(min_length=1, max_length=100, pattern=USER_NAME_PATTERN, description="user name")]
TokenId = Annotated[int, Path(ge=1, le=2**63 - 1, description="token id (GET /users/{name}/tokens)")]
SECONDS_PER_DAY = 86400.0


def expires_at_s(expires_in_days: float | None) -> float | None:
    """Unix time (s) ``expires_in_days`` from now; None = never."""
    return None if expires_in_days is None else time.time() + expires_in_days * SECONDS_PER_DAY


def token_view(row: dict[str, Any]) -> dict[str, Any]:
    """A token's metadata with units in the names (never the token itself)."""
    expires = row.get("expires_at")
    return {"id": row["id"], "user": row["user_name"], "created_at_s": row["created_at"], "expires_at_s": expires,
            "revoked_at_s": row.get("revoked_at"), "revoked_by": row.get("revoked_by"),
            "active": token_active(row)}


def _existing_user(db: Database, name: str) -> None:
    if not db.user_exists(name):
        raise HTTPException(404, f"user '{name}' not found")


@router.get("/users/{name}/tokens")
def list_tokens(name: UserName, db: DatabaseDep, _: auth.Principal = Depends(auth.admin)) -> list[dict[str, Any]]:
    """The user's tokens: id, created/expires/revoked times (Unix s), active."""
    _existing_user(db, name)
    return [token_view(row) for row in db.tokens(name)]


@router.post("/users/{name}/tokens", status_code=201)
def issue_token(name: UserName, request: Request, db: DatabaseDep, body: Annotated[TokenIn | None, Body()] = None,
                _: auth.Principal = Depends(auth.admin)) -> dict[str, Any]:
    """A new token for the user (shown once, stored hashed); ``expires_in_days`` optional."""
    body = body or TokenIn()
    issued = db.issue_token(name, expires_at_s(body.expires_in_days))
    if issued is None:
        raise HTTPException(404, f"user '{name}' not found")
    token_id, token = issued
    request.state.audit_detail = f"issued token {token_id} for {name}"
    row = next(row for row in db.tokens(name) if row["id"] == token_id)
    return {**token_view(row), "token": token}


@router.delete("/users/{name}/tokens")
def revoke_user_tokens(name: UserName, request: Request, db: DatabaseDep,
                       principal: auth.Principal = Depends(auth.admin)) -> dict[str, Any]:
    """Revoke every active token of the user (at once)."""
    _existing_user(db, name)
    count = db.revoke_user_tokens(name, by=principal.name)
    request.state.audit_detail = f"revoked {count} token(s) of {name}"
    return {"user": name, "revoked": count}


@router.delete("/tokens/{token_id}")
def revoke_token(token_id: TokenId, request: Request, db: DatabaseDep,
                 principal: auth.Principal = Depends(auth.admin)) -> dict[str, Any]:
    """Revoke one token by id (at once); 404 if there is no such token or it is already revoked."""
    if not db.revoke_token(token_id, by=principal.name):
        raise HTTPException(404, f"no active token with id {token_id}")
    request.state.audit_detail = f"revoked token {token_id}"
    return {"id": token_id, "revoked": True}
