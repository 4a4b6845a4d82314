"""Bearer-token auth with ordered roles: viewer < operator < engineer < admin.

``require("operator")`` is a FastAPI dependency that answers 401 (no, unknown, revoked or expired
token), 429 (too many failed sign-ins from the client, ``service.api.sign_in_limit``) or 403 (role
too low) as JSON, and leaves the principal on ``request.state`` for the audit log. Every request
looks its token up again, so a revocation takes effect with the next request.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pzdrig.service.api.deps import DatabaseDep
from pzdrig.service.api.sign_in_limit import SignInLimiter
from pzdrig.service.storage.users import ROLES, token_active

bearer = HTTPBearer(auto_error=False, description="token from `pzdrig users add NAME --role ROLE`")


@dataclass(frozen=True)
class Principal:
    name: str
    role: str
    token_id: int | None = None

    def at_least(self, role: str) -> bool:
        return ROLES.index(self.role) >= ROLES.index(role)


def client_address(request: Request) -> str:
    """The client's IP address (behind a reverse proxy: run uvicorn with its proxy-headers options)."""
    return request.client.host if request.client else "unknown"


def _refusal(record: dict | None) -> str:
    if record is not None and record.get("revoked"):
        return "token revoked: ask an admin for a new one"
    if record is not None:
        when = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(record["expires_at"]))
        return f"token expired at {when}: ask an admin for a new one"
    return "invalid or revoked token"


def require(role: str, never_blocked: bool = False):
    """Dependency: the caller's principal, at least ``role``.

    A client over the failed sign-in limit gets 429 with ``Retry-After`` before its token is looked
    at; with ``never_blocked`` (the e-stop) a valid token still passes then.
    """
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}")

    def dependency(request: Request, db: DatabaseDep,
                   credentials: HTTPAuthorizationCredentials | None = Depends(bearer)) -> Principal:
        if credentials is None or not credentials.credentials:
            raise HTTPException(401, "missing bearer token: send 'Authorization: Bearer <token>'",
                                headers={"WWW-Authenticate": "Bearer"})
        limiter: SignInLimiter = request.app.state.sign_in_limiter
        client = client_address(request)
        retry_after_s = limiter.retry_after_s(client)
        if retry_after_s and not never_blocked:
            raise _too_many(limiter, retry_after_s)
        record = db.token_record(credentials.credentials)
        if record is None or not token_active(record):
            limiter.failed(client)
            if retry_after_s:
                raise _too_many(limiter, retry_after_s)
            raise HTTPException(401, _refusal(record), headers={"WWW-Authenticate": "Bearer"})
        principal = Principal(record["name"], record["role"], record["token_id"])
        request.state.principal = principal
        if not principal.at_least(role):
            raise HTTPException(403, f"role '{principal.role}' may not do this: needs '{role}' or above "
                                     f"(roles: {' < '.join(ROLES)})")
        return principal

    dependency.__name__ = f"require_{role}"
    return dependency


def _too_many(limiter: SignInLimiter, retry_after_s: int) -> HTTPException:
    return HTTPException(429, f"too many failed sign-ins from this address: {limiter.limit} within "
                              f"{limiter.window_s} s; retry after {retry_after_s} s",
                         headers={"Retry-After": str(retry_after_s)})


viewer = require("viewer")
operator = require("operator")
engineer = require("engineer")
admin = require("admin")
estop_any_role = require("viewer", never_blocked=True)
