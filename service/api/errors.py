"""JSON error handlers: every error is ``{"error": kind, "detail": ...}``; 422s name field and limit."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.engine.states import InvalidTransition
from service.sequences import LimitError

ERROR_KINDS = {400: "bad_request", 401: "unauthorized", 403: "forbidden", 404: "not_found", 405: "method_not_allowed",
               409: "conflict", 422: "validation_error", 429: "too_many_requests", 503: "unavailable"}
LIMIT_KEYS = ("le", "ge", "lt", "gt", "max_length", "min_length", "pattern", "expected")


class SequenceLimitErrors(Exception):
    def __init__(self, errors: list[LimitError], prefix: str = "sequence") -> None:
        self.errors = errors
        self.prefix = prefix


def field_path(loc: tuple | list) -> str:
    parts = [p for p in loc if p not in ("body", "query", "path")]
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


def install(app: FastAPI) -> None:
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
