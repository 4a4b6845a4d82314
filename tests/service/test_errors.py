"""The catch-all for unexpected exceptions: real routes of the real app that raise, over TestClient and
over a real uvicorn socket; the answer is a 500 problem document whose error id is logged with the
traceback, and the audit log still records the call."""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

import httpx
import pytest
from fastapi import Depends, FastAPI
from fastapi.testclient import TestClient
from pzdrig.service.api.app import API_PREFIX, create_app
from pzdrig.service.runtime import Service
from pzdrig.service.settings import Settings

SECRET = "/srv/secret/path/in/the/message"


def boom() -> None:
    raise RuntimeError(f"kaputt at {SECRET}")


@pytest.fixture
def app(tmp_path: Path):
    service = Service(Settings(data_dir=tmp_path))  # no rig: these routes never touch it
    app = create_app(service, manage_lifecycle=False)

    @app.post(f"{API_PREFIX}/test/sync-raises")
    def sync_raises() -> dict:
        boom()
        return {}

    @app.get(f"{API_PREFIX}/test/async-raises")
    async def async_raises() -> dict:
        raise KeyError(SECRET)

    @app.get(f"{API_PREFIX}/test/dependency-raises")
    def dependency_raises(_: None = Depends(boom)) -> dict:
        return {}

    yield app
    service.db.close()


def assert_problem(response: httpx.Response, caplog: pytest.LogCaptureFixture, exception: str) -> str:
    assert response.status_code == 500
    assert response.headers["content-type"] == "application/problem+json"
    body = response.json()
    assert {"type", "title", "status", "detail", "error_id", "error"} <= set(body)
    assert body["status"] == 500 and body["error"] == "internal_error" and body["title"] == "Internal Server Error"
    assert SECRET not in response.text and "secret" not in response.text  # nothing of the server's
    error_id = body["error_id"]
    assert len(error_id) == 16 and error_id in body["detail"] and response.headers["x-error-id"] == error_id
    records = [r for r in caplog.records if error_id in r.getMessage()]
    assert len(records) == 1, [r.getMessage() for r in caplog.records]
    assert records[0].levelno == logging.ERROR and records[0].exc_info is not None
    assert records[0].exc_info[0].__name__ == exception and SECRET in str(records[0].exc_info[1])
    return error_id


@pytest.mark.parametrize(("method", "path", "exception"), [
    ("POST", "/test/sync-raises", "RuntimeError"),
    ("GET", "/test/async-raises", "KeyError"),
    ("GET", "/test/dependency-raises", "RuntimeError"),
])
def test_unexpected_exception_is_a_logged_problem_document(app: FastAPI, caplog: pytest.LogCaptureFixture,
                                                           method: str, path: str, exception: str) -> None:
    caplog.set_level(logging.ERROR, logger="pzdrig.service.api.errors")
    with TestClient(app) as client:  # raise_server_exceptions: an exception escaping the app fails here
        response = client.request(method, API_PREFIX + path)
    assert_problem(response, caplog, exception)


def test_the_audit_log_records_the_failed_call(app: FastAPI) -> None:
    with TestClient(app) as client:
        assert client.post(f"{API_PREFIX}/test/sync-raises", json={"a": 1}).status_code == 500
    rows = app.state.service.db.query("SELECT * FROM audit WHERE path = ?", (f"{API_PREFIX}/test/sync-raises",))
    assert [row["status"] for row in rows] == [500]


def test_an_outer_middleware_failing_is_still_a_problem_document(app: FastAPI,
                                                                 caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.ERROR, logger="pzdrig.service.api.errors")

    @app.middleware("http")
    async def broken(request, call_next):  # outside every other middleware, as a later one would be
        if request.url.path.endswith("/health"):
            raise ValueError(SECRET)
        return await call_next(request)

    with TestClient(app, raise_server_exceptions=False) as client:
        response = client.get(f"{API_PREFIX}/health")
    assert_problem(response, caplog, "ValueError")


def test_problem_document_over_real_uvicorn(app: FastAPI, caplog: pytest.LogCaptureFixture) -> None:
    import uvicorn

    caplog.set_level(logging.ERROR, logger="pzdrig.service.api.errors")
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning", lifespan="off"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 20
        while not server.started:
            assert time.monotonic() < deadline and thread.is_alive(), "uvicorn did not start"
            time.sleep(0.02)
        port = server.servers[0].sockets[0].getsockname()[1]
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10) as client:
            response = client.post(f"{API_PREFIX}/test/sync-raises")
            assert_problem(response, caplog, "RuntimeError")
            assert client.get(f"{API_PREFIX}/health").status_code == 200  # the server carries on
    finally:
        server.should_exit = True
        thread.join(10)
