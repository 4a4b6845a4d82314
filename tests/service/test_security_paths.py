"""Path traversal on every endpoint that takes a name or a path (run ids, job ids, plot names, damper
ids, template names, sequence and token ids, user names, the static web assets): ``../``, encoded
``%2e%2e%2f``, absolute paths and NUL bytes answer 404 or 422, and no file outside the data dir / web dir
is served. Sentinel files lie next to the data dir and in it, outside any run or job folder.
Encoded forms go through the app in-process; literal ``../`` through a real uvicorn on 127.0.0.1 with a
raw socket (an HTTP client would normalise it away)."""

from __future__ import annotations

import shutil
import socket
import threading
import time
from urllib.parse import unquote

import pytest

SENTINEL = b"PZDRIG-SENTINEL-4f1c9b"
JOB_ID = "ident-20000101T000000-5e5e5e"
# a literal ".." is resolved by the HTTP client before it is sent: test_literal_traversal_... sends it raw
ATTACKS = ["%2e%2e", ".%2e", "%2e.", "..%2f", "%2e%2e%2f", "..%2fsecret.png", "%2e%2e%2fsecret.png", "%2e%2e%2f%2e%2e%2fsecret.png",
           "..%5csecret.png", "%2fetc%2fpasswd", "%252e%252e%252fsecret.png", "secret.png%00", "%00", "a%00b",
           "....%2f%2f", "%2e%2e%2f%2e%2e%2f%2e%2e%2f%2e%2e%2fetc%2fpasswd"]
# (method, path with {x} for the attacked part, role)
ENDPOINTS = [
    ("GET", "/api/v1/runs/{x}", "viewer"), ("GET", "/api/v1/runs/{x}/documents", "viewer"),
    ("GET", "/api/v1/runs/{x}/summary", "viewer"), ("GET", "/api/v1/runs/{x}/data.csv", "viewer"),
    ("GET", "/api/v1/runs/{x}/data.parquet", "viewer"), ("GET", "/api/v1/runs/{x}/data.mf4", "viewer"),
    ("GET", "/api/v1/runs/{x}/plots/loops.png", "viewer"), ("GET", "/api/v1/runs/{x}/events?max_seconds=0.05", "viewer"),
    ("POST", "/api/v1/runs/{x}/pause", "operator"), ("POST", "/api/v1/runs/{x}/hold", "operator"),
    ("POST", "/api/v1/runs/{x}/resume", "operator"), ("POST", "/api/v1/runs/{x}/abort", "operator"),
    ("POST", "/api/v1/runs/{x}/replay", "operator"),
    ("GET", "/api/v1/identifications/{x}", "viewer"), ("POST", "/api/v1/identifications/{x}/accept", "engineer"),
    ("GET", "/api/v1/identifications/{x}/plots/c_eq.png", "viewer"),
    ("GET", "/api/v1/identifications/" + JOB_ID + "/plots/{x}", "viewer"),
    ("GET", "/api/v1/dampers/{x}", "viewer"), ("GET", "/api/v1/dampers/{x}/controller-params", "viewer"),
    ("POST", "/api/v1/sequences/templates/{x}", "viewer"), ("GET", "/api/v1/sequences/{x}", "viewer"),
    ("GET", "/api/v1/users/{x}/tokens", "admin"), ("POST", "/api/v1/users/{x}/tokens", "admin"),
    ("DELETE", "/api/v1/users/{x}/tokens", "admin"), ("DELETE", "/api/v1/tokens/{x}", "admin"),
    ("GET", "/web/{x}", None),
]


@pytest.fixture(scope="module")
def planted(sim_api):
    """Sentinels next to the data dir and in it (outside runs/ and job folders), plus one real job
    folder with a plot, so that the plot endpoint itself is shown to serve."""
    data_dir = sim_api.service.data_dir
    places = [data_dir.parent / "secret.png", data_dir / "secret.png", data_dir / "runs" / "secret.png",
              data_dir / "identifications" / "secret.png", data_dir / "identifications" / "c_eq.png",
              data_dir / "c_eq.png", data_dir.parent / "c_eq.png"]  # where a job id '..' would point
    for place in places:
        place.parent.mkdir(parents=True, exist_ok=True)
        place.write_bytes(b"\x89PNG" + SENTINEL)
    job_dir = data_dir / "identifications" / JOB_ID
    job_dir.mkdir(parents=True, exist_ok=True)
    (job_dir / "c_eq.png").write_bytes(b"\x89PNG-the-real-plot")
    sim_api.service.db.execute("INSERT OR IGNORE INTO identifications (id, state, request, created_at) "
                               "VALUES (?, 'completed', '{}', 0)", (JOB_ID,))
    yield sim_api
    for place in places:
        place.unlink(missing_ok=True)
    shutil.rmtree(job_dir, ignore_errors=True)


def assert_refused(response, where: str) -> None:
    assert response.status_code in (404, 422), f"{where}: {response.status_code} {response.text[:200]}"
    assert SENTINEL not in response.content and b"root:x:0:0" not in response.content, where
    assert b"def create_app" not in response.content, where


def test_the_real_plot_is_served(planted) -> None:
    response = planted.get(f"/identifications/{JOB_ID}/plots/c_eq.png")
    assert response.status_code == 200 and response.content == b"\x89PNG-the-real-plot"
    assert planted.client.get("/web/app.js").status_code == 200


@pytest.mark.parametrize("method,template,role", ENDPOINTS, ids=[f"{m} {t}" for m, t, _ in ENDPOINTS])
def test_encoded_traversal_is_refused_everywhere(planted, method: str, template: str, role: str | None) -> None:
    absolute = "%2f".join(["", *str(planted.service.data_dir / "secret.png").strip("/").split("/")])
    for attack in [*ATTACKS, absolute]:
        path = template.replace("{x}", attack)
        response = planted.client.request(method, path, headers=planted.headers(role) if role else {},
                                          follow_redirects=False)
        if response.status_code == 307:  # '..%2f' decodes to '../': Starlette's trailing-slash redirect to
            # the same path without the slash (nothing resolved or served; a client then resolves the '..')
            assert response.headers["location"].endswith(unquote(path).rstrip("/")), response.headers["location"]
            assert SENTINEL not in response.content
            continue
        assert_refused(response, f"{method} {path}")


class RawServer:
    """The session's service behind a second app on a real uvicorn (127.0.0.1, free port) in a thread."""

    def __init__(self, service) -> None:
        import uvicorn
        from pzdrig.service.api.app import create_app

        from tests.service.live import free_port

        self.port = free_port()
        self.server = uvicorn.Server(uvicorn.Config(create_app(service, manage_lifecycle=False), host="127.0.0.1",
                                                    port=self.port, log_level="warning", lifespan="off"))
        self.thread = threading.Thread(target=self.server.run, name="raw-uvicorn", daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            assert time.monotonic() < deadline and self.thread.is_alive(), "uvicorn did not start"
            time.sleep(0.05)

    def get(self, target: str, token: str) -> tuple[int, bytes]:
        """Send ``GET target`` exactly as written (no normalisation); (status, whole response)."""
        request = (f"GET {target} HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {token}\r\n"
                   f"Connection: close\r\n\r\n").encode()
        with socket.create_connection(("127.0.0.1", self.port), timeout=10) as sock:
            sock.sendall(request)
            chunks = []
            while chunk := sock.recv(65536):
                chunks.append(chunk)
        answer = b"".join(chunks)
        return int(answer.split(b" ", 2)[1]), answer

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(10)


@pytest.fixture(scope="module")
def raw_server(planted):
    server = RawServer(planted.service)
    yield server
    server.stop()


LITERAL = ["/web/../api/app.py", "/web/../../service/api/app.py", "/web/..%2fapi%2fapp.py", "/web/%2e%2e/api/app.py",
           "/web/./../api/app.py", "/web//../api/app.py", "/api/v1/runs/../../secret.png",
           "/api/v1/runs/../secret.png/documents", "/api/v1/identifications/../plots/secret.png",
           f"/api/v1/identifications/{JOB_ID}/plots/../secret.png",
           f"/api/v1/identifications/{JOB_ID}/plots/../../secret.png",
           f"/api/v1/identifications/{JOB_ID}/plots/..%2f..%2fsecret.png",
           "/api/v1/identifications/..%2f/plots/secret.png", "/api/v1/dampers/../../../secret.png",
           "/api/v1/runs/%2e%2e%2f%2e%2e%2f%2e%2e%2fsecret.png/data.csv", "/web/%00", "/web/app.js%00.png"]


@pytest.mark.parametrize("target", LITERAL)
def test_literal_traversal_over_real_http_is_refused(raw_server, planted, target: str) -> None:
    status, answer = raw_server.get(target, planted.tokens["admin"])
    assert status in (404, 422), f"{target}: {answer[:300]!r}"
    assert SENTINEL not in answer and b"def create_app" not in answer, target


def test_the_raw_server_serves_real_assets(raw_server, planted) -> None:
    status, answer = raw_server.get("/web/app.js", planted.tokens["viewer"])
    assert status == 200 and len(answer) > 100
    status, answer = raw_server.get(f"/api/v1/identifications/{JOB_ID}/plots/c_eq.png", planted.tokens["viewer"])
    assert status == 200 and answer.endswith(b"\x89PNG-the-real-plot")


def test_health_names_no_server_path(sim_api) -> None:
    """The one unauthenticated answer tells no directory of the server."""
    health = sim_api.client.get("/api/v1/health")
    assert health.status_code == 200 and health.json()["status"] == "ok"
    assert str(sim_api.service.data_dir.resolve()) not in health.text and "/tmp" not in health.text
