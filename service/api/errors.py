"""JSON error handlers: every error is ``{"error": kind, "detail": ...}``; 422s name field and limit.

An unexpected exception is caught in one place (``problem_response``): the client gets a 500 problem
document (RFC 9457, ``application/problem+json``) with an ``error_id`` and no server detail; the log
gets the traceback under that id.
"""

from __future__ import annotations

import contextlib
import logging
import secrets
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pzdrig.service.engine.states import InvalidTransition
from pzdrig.service.sequences import UNION_TAGS, LimitError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

ERROR_KINDS = {400: "bad_request", 401: "unauthorized", 403: "forbidden", 404: "not_found", 405: "method_not_allowed",
               409: "conflict", 422: "validation_error", 429: "too_many_requests", 503: "unavailable"}
LIMIT_KEYS = ("le", "ge", "lt", "gt", "max_length", "min_length", "pattern", "expected")
PROBLEM_TYPE = "urn:pzdrig:problem:internal-error"
ERROR_ID_ATTRIBUTE = "pzdrig_error_id"
log = logging.getLogger(__name__)


class SequenceLimitErrors(Exception):
    def __init__(self, errors: list[LimitError], prefix: str = "sequence") -> None:
        self.errors = errors
        self.prefix = prefix


def field_path(loc: tuple | list) -> str:
    """``steps[0].excitation.amplitude_mm`` from pydantic's location (without the union tag it adds
    after ``excitation``/``input``: ``steps, 0, excitation, triangle, amplitude_mm``)."""
    parts: list = []
    for part in loc:
        if part in ("body", "query", "path"):
            continue
        if parts and isinstance(part, str) and part in UNION_TAGS.get(str(parts[-1]), ()):
            continue
        parts.append(part)
    path = ""
    for part in parts:
        path += f"[{part}]" if isinstance(part, int) else (f".{part}" if path else str(part))
    return path or "body"


def limit_of(ctx: dict[str, Any] | None) -> Any:
    if not ctx:
        return None
    for key in LIMIT_KEYS:
        if key in ctx:
            value = ctx[key]
            return value if isinstance(value, (int, float, str)) else str(value)
    return None


def validation_items(errors: list[dict[str, Any]]) -> list[dict[str, Any]]:
    items = []
    for error in errors:
        field = field_path(error.get("loc", ()))
        limit = limit_of(error.get("ctx"))
        message = error.get("msg", "invalid")
        items.append({"field": field, "message": f"{field}: {message}", "limit": limit, "type": error.get("type"),
                      "input": error.get("input") if isinstance(error.get("input"), (int, float, str)) else None})
    return items


def log_unexpected(request: Request, exc: BaseException) -> str:
    """Log ``exc`` with its traceback under a new error id (once per exception); return the id."""
    error_id = getattr(exc, ERROR_ID_ATTRIBUTE, None)
    if error_id is None:
        error_id = secrets.token_hex(8)
        log.error("unexpected %s on %s %s [error_id=%s]", type(exc).__name__, request.method,
                  request.url.path, error_id, exc_info=exc)
        with contextlib.suppress(AttributeError):  # an exception type with __slots__: it may be logged twice
            setattr(exc, ERROR_ID_ATTRIBUTE, error_id)
    return error_id


def problem_response(request: Request, exc: BaseException) -> JSONResponse:
    """The 500 answer to an unexpected exception (logged by ``log_unexpected``)."""
    error_id = log_unexpected(request, exc)
    detail = (f"unexpected error while handling {request.method} {request.url.path}; "
              f"the service log holds its traceback under error_id {error_id}")
    body = {"type": PROBLEM_TYPE, "title": "Internal Server Error", "status": 500, "detail": detail,
            "instance": request.url.path, "error_id": error_id, "error": "internal_error"}
    return JSONResponse(body, 500, media_type="application/problem+json", headers={"X-Error-Id": error_id})


class CatchUnexpected:
    """ASGI middleware just outside the routes: an exception they raise becomes ``problem_response``,
    so the middlewares outside it (the audit log) see a 500 response rather than an exception.
    Once a response has started (a stream failing midway) the exception is logged and re-raised."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracked_send(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, receive, tracked_send)
        except Exception as exc:
            request = Request(scope)
            if started:  # too late for a problem document: log it, and let the server drop the connection
                log_unexpected(request, exc)
                raise
            await problem_response(request, exc)(scope, receive, send)


def install(app: FastAPI) -> None:
    """The error handlers, and ``CatchUnexpected`` as the innermost middleware: call this before
    adding any other middleware. ``Exception`` is also handled (by Starlette's outermost
    ServerErrorMiddleware) for what an outer middleware raises."""
    app.add_middleware(CatchUnexpected)

    @app.exception_handler(Exception)
    async def on_unexpected(request: Request, exc: Exception) -> JSONResponse:
        return problem_response(request, exc)

    @app.exception_handler(RequestValidationError)
    async def on_validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse({"error": "validation_error", "detail": validation_items(list(exc.errors()))}, 422)

    @app.exception_handler(SequenceLimitErrors)
    async def on_limits(request: Request, exc: SequenceLimitErrors) -> JSONResponse:
        detail = []
        for error in exc.errors:
            item = error.to_dict()
            item["field"] = f"{exc.prefix}.{item['field']}" if exc.prefix else item["field"]
            item["message"] = f"{item['field']}: {error.message} (limit {error.limit:g})"
            detail.append(item)
        return JSONResponse({"error": "validation_error", "detail": detail}, 422)

    @app.exception_handler(InvalidTransition)
    async def on_transition(request: Request, exc: InvalidTransition) -> JSONResponse:
        return JSONResponse({"error": "conflict", "detail": str(exc), "state": exc.current.value}, 409)

    @app.exception_handler(StarletteHTTPException)
    async def on_http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return JSONResponse({"error": ERROR_KINDS.get(exc.status_code, "error"), "detail": exc.detail},
                            exc.status_code, headers=getattr(exc, "headers", None))
