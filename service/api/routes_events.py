"""Live events over SSE: state changes, progress, faults, run documents, decimated samples."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, Depends, HTTPException, Query, Request
from fastapi.responses import StreamingResponse
from pzdrig.service.api import auth
from pzdrig.service.api.deps import ServiceDep
from pzdrig.service.api.params import RunId
from pzdrig.service.runtime import Service

router = APIRouter(tags=["events"])
KEEPALIVE_S = 10.0
TOKEN_CHECK_S = 1.0
"""An open stream re-checks its token this often (s) and ends once the token is revoked or expired."""
TOKEN_ENDED = 'event: auth\ndata: {"error": "unauthorized", "detail": "token revoked or expired"}\n\n'


def _stream(request: Request, service: Service, run_id: str | None, max_seconds: float | None,
            principal: auth.Principal) -> StreamingResponse:
    hub, db = service.hub, service.db
    subscription = hub.subscribe(run_id)
    loop = asyncio.get_running_loop()
    deadline = None if max_seconds is None else loop.time() + max_seconds

    async def events():
        try:
            yield "retry: 2000\n\n"
            last_sent = loop.time()
            while True:
                timeout = TOKEN_CHECK_S if deadline is None else min(TOKEN_CHECK_S, deadline - loop.time())
                if timeout <= 0 or await request.is_disconnected():
                    break
                if principal.token_id is not None and not db.token_is_active(principal.token_id):
                    yield TOKEN_ENDED
                    break
                try:
                    event, payload = await asyncio.wait_for(subscription.queue.get(), timeout)
                except TimeoutError:
                    if loop.time() - last_sent >= KEEPALIVE_S:
                        yield ": keepalive\n\n"
                        last_sent = loop.time()
                    continue
                yield f"event: {event}\ndata: {payload}\n\n"
                last_sent = loop.time()
        finally:
            hub.unsubscribe(subscription)

    return StreamingResponse(events(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})


@router.get("/events", response_class=StreamingResponse)
async def all_events(request: Request, service: ServiceDep, max_seconds: float | None = Query(None, gt=0, le=86400),
                     principal: auth.Principal = Depends(auth.viewer)) -> StreamingResponse:
    """Every live event (text/event-stream); ``max_seconds`` closes the stream after that long; a revoked
    or expired token ends it with an ``auth`` event."""
    return _stream(request, service, None, max_seconds, principal)


@router.get("/runs/{run_id}/events", response_class=StreamingResponse)
async def run_events(run_id: RunId, request: Request, service: ServiceDep, max_seconds: float | None = Query(None, gt=0, le=86400),
                     principal: auth.Principal = Depends(auth.viewer)) -> StreamingResponse:
    """Live events of one run (text/event-stream)."""
    if service.db.get_run(run_id) is None:
        raise HTTPException(404, f"run '{run_id}' not found")
    return _stream(request, service, run_id, max_seconds, principal)
