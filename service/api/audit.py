"""Audit log of every state-changing API call (POST/PUT/PATCH/DELETE under the API prefix).

An ASGI middleware: it records the caller (the principal that ``service.api.auth`` left on the
request state, None when the token was missing or refused), method, path, status, the route's
``audit_detail`` and the request: query string and body, the body bounded to ``max_body_bytes``, with
every value of a key naming a token, password or secret replaced by ``<redacted>``. Refused calls
(401/403/422/429) and failures (500) are recorded too. Multipart bodies (uploads) are kept as their
size only.
"""

from __future__ import annotations

import json
import logging
import re
from typing import Any
from urllib.parse import parse_qsl

log = logging.getLogger(__name__)

STATE_CHANGING = frozenset({"POST", "PUT", "PATCH", "DELETE"})
REDACTED = "<redacted>"
SECRET_KEY = re.compile(r"token|password|secret|authorization", re.IGNORECASE)
# "key": "value" pairs in a body too long (or too broken) to parse as JSON
SECRET_PAIR = re.compile(r'("[^"]*(?:token|password|secret|authorization)[^"]*"\s*:\s*)"(?:[^"\\]|\\.)*"?',
                         re.IGNORECASE)


def redact(value: Any) -> Any:
    """``value`` with every dict value under a secret-looking key replaced (recursive)."""
    if isinstance(value, dict):
        return {k: REDACTED if SECRET_KEY.search(str(k)) else redact(v) for k, v in value.items()}
    if isinstance(value, list):
        return [redact(v) for v in value]
    return value


def _json_or_none(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return None


def request_record(query: bytes, content_type: str, body: bytes, size_bytes: int, max_body_bytes: int) -> str:
    """The JSON text stored in the audit entry's ``request`` column."""
    record: dict[str, Any] = {"size_bytes": size_bytes}
    if query:
        record["query"] = redact(dict(parse_qsl(query.decode("latin-1"), keep_blank_values=True)))
    if content_type:
        record["content_type"] = content_type
    if size_bytes and content_type.startswith("multipart/"):
        record["body"] = None  # uploaded files: size only
    elif size_bytes:
        text = body.decode("utf-8", errors="replace")
        truncated = size_bytes > len(body)
        parsed = None if truncated else _json_or_none(text)
        record["body"] = redact(parsed) if parsed is not None else SECRET_PAIR.sub(rf'\1"{REDACTED}"', text)
        if truncated:
            record["body_truncated_at_bytes"] = max_body_bytes
    return json.dumps(record)


class AuditMiddleware:
    """ASGI middleware writing one audit row per state-changing call to ``service.db``."""

    def __init__(self, app: Any, service: Any, prefix: str, max_body_bytes: int = 4096) -> None:
        self.app = app
        self.service = service
        self.prefix = prefix
        self.max_body_bytes = max_body_bytes

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http" or scope["method"] not in STATE_CHANGING or not scope["path"].startswith(self.prefix):
            await self.app(scope, receive, send)
            return
        state = scope.setdefault("state", {})
        body = bytearray()
        size = [0]
        status = [500]

        async def receive_and_keep() -> dict:
            message = await receive()
            if message["type"] == "http.request":
                chunk = message.get("body", b"")
                size[0] += len(chunk)
                room = self.max_body_bytes - len(body)
                if room > 0:
                    body.extend(chunk[:room])
            return message

        async def send_and_note(message: dict) -> None:
            if message["type"] == "http.response.start":
                status[0] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive_and_keep, send_and_note)
        finally:
            self._write(scope, state, bytes(body), size[0], status[0])

    def _write(self, scope: dict, state: dict, body: bytes, size_bytes: int, status: int) -> None:
        principal = state.get("principal")
        headers = dict(scope.get("headers") or [])
        content_type = headers.get(b"content-type", b"").decode("latin-1")
        try:
            request = request_record(scope.get("query_string", b""), content_type, body, size_bytes,
                                     self.max_body_bytes)
            self.service.db.add_audit_entry(principal.name if principal else None, principal.role if principal else None,
                                  scope["method"], scope["path"], status, state.get("audit_detail", ""), request)
        except Exception:  # the database is closed during shutdown
            log.warning("audit entry for %s %s (%s) not written", scope["method"], scope["path"], status,
                        exc_info=True)
