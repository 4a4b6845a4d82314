"""Sign-in rate limit, token expiry and revocation, CORS: real `pzdrig serve --sim` under uvicorn on
127.0.0.1, real HTTP from several loopback source addresses (one client each); the CLI against the
same data directory while the service runs."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import httpx
import pytest

from tests.service.live import PZDRIG, ServeProcess, add_user

LIMIT = 3
WINDOW_S = 3
ORIGIN = "http://lab.example"


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory):
    data_dir = tmp_path_factory.mktemp("security")
    config = data_dir / "pzdrig.toml"
    config.write_text("")
    admin = add_user(data_dir, "root", "admin")
    viewer = add_user(data_dir, "val", "viewer")
    env = {"PZDRIG_SIM": "true", "PZDRIG_AUTH_FAILURE_LIMIT": str(LIMIT), "PZDRIG_AUTH_FAILURE_WINDOW_S": str(WINDOW_S),
           "PZDRIG_CORS_ORIGINS": json.dumps([ORIGIN])}
    server = ServeProcess(data_dir, config, extra_env=env)
    try:
        yield server, data_dir, {"admin": admin, "viewer": viewer}
    finally:
        server.stop()


def client_from(server: ServeProcess, address: str, token: str | None = None) -> httpx.Client:
    """An HTTP client whose connections come from ``address`` (a loopback address: its own client)."""
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    return httpx.Client(base_url=f"{server.url}/api/v1", headers=headers, timeout=10,
                        transport=httpx.HTTPTransport(local_address=address))


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def test_failed_sign_ins_are_rate_limited_per_client(served) -> None:
    server, _, tokens = served
    with client_from(server, "127.0.0.2") as a, client_from(server, "127.0.0.3") as b:
        for _ in range(2 * LIMIT):  # successes do not count
            assert a.get("/rig/status", headers=bearer(tokens["viewer"])).status_code == 200
        for attempt in range(LIMIT):
            refused = a.get("/runs", headers=bearer(f"guess-{attempt}"))
            assert refused.status_code == 401, refused.text
        blocked = a.get("/runs", headers=bearer("guess-more"))
        assert blocked.status_code == 429 and blocked.json()["error"] == "too_many_requests"
        retry_after_s = int(blocked.headers["retry-after"])
        assert 1 <= retry_after_s <= WINDOW_S
        assert f"{LIMIT} within {WINDOW_S} s" in blocked.json()["detail"]
        # blocked before the token is looked at: a valid token from the same client waits too ...
        assert a.get("/runs", headers=bearer(tokens["viewer"])).status_code == 429
        assert a.get("/runs").status_code == 401  # no token: not a sign-in attempt
        # ... except the e-stop, which a valid token may always send (an invalid one may not)
        assert a.post("/rig/estop", headers=bearer("guess-estop")).status_code == 429
        stopped = a.post("/rig/estop", headers=bearer(tokens["viewer"]), json={"reason": "while blocked"})
        assert stopped.status_code == 202, stopped.text
        # another client is not affected
        assert b.get("/runs", headers=bearer(tokens["viewer"])).status_code == 200
        time.sleep(retry_after_s + 0.2)
        assert a.get("/runs", headers=bearer(tokens["viewer"])).status_code == 200
        assert b.post("/rig/reset", headers=bearer(tokens["admin"])).status_code == 200
        audit = b.get("/audit", headers=bearer(tokens["admin"]), params={"path_prefix": "/api/v1/rig/estop"}).json()
    assert any(e["status"] == 429 and e["user_name"] is None for e in audit)
    assert any(e["status"] == 202 and e["user_name"] == "val" and "while blocked" in e["detail"] for e in audit)


def test_token_expiry_and_revocation_take_effect_at_once(served) -> None:
    server, _, tokens = served
    with client_from(server, "127.0.0.4", tokens["admin"]) as admin, client_from(server, "127.0.0.4") as anyone:
        created = admin.post("/users", json={"name": "eve", "role": "operator", "expires_in_days": 2.0 / 86400})
        assert created.status_code == 201, created.text
        short = created.json()["token"]
        assert created.json()["expires_at_s"] == pytest.approx(time.time() + 2.0, abs=1.5)
        assert anyone.get("/runs", headers=bearer(short)).status_code == 200
        listed = admin.get("/users/eve/tokens").json()
        assert len(listed) == 1 and listed[0]["expires_at_s"] == created.json()["expires_at_s"] and listed[0]["active"]
        assert "token" not in listed[0]
        time.sleep(max(0.0, created.json()["expires_at_s"] - time.time()) + 0.3)
        expired = anyone.get("/runs", headers=bearer(short))
        assert expired.status_code == 401 and "token expired at" in expired.json()["detail"]
        assert admin.get("/users/eve/tokens").json()[0]["active"] is False

        issued = admin.post("/users/eve/tokens", json={})
        assert issued.status_code == 201 and issued.json()["expires_at_s"] is None
        token, token_id = issued.json()["token"], issued.json()["id"]
        assert anyone.get("/runs", headers=bearer(token)).status_code == 200
        assert admin.delete(f"/tokens/{token_id}").json() == {"id": token_id, "revoked": True}
        revoked = anyone.get("/runs", headers=bearer(token))  # the very next request
        assert revoked.status_code == 401 and "token revoked" in revoked.json()["detail"]
        assert admin.delete(f"/tokens/{token_id}").status_code == 404
        assert admin.post("/users/nobody/tokens", json={}).status_code == 404
        assert admin.post("/users/eve/tokens", json={"expires_in_days": -1}).status_code == 422

        both = [admin.post("/users/eve/tokens").json()["token"] for _ in range(2)]
        assert admin.delete("/users/eve/tokens").json() == {"user": "eve", "revoked": 2}
        with client_from(server, "127.0.0.8") as fresh:  # 127.0.0.4 may be at its failed sign-in limit
            assert [fresh.get("/runs", headers=bearer(t)).status_code for t in both] == [401, 401]
        entries = admin.get("/audit", params={"user": "root", "since_s": time.time() - 60}).json()
    revocations = [e for e in entries if e["method"] == "DELETE"]
    assert {e["path"] for e in revocations} == {f"/api/v1/tokens/{token_id}", "/api/v1/users/eve/tokens"}
    assert any(e["detail"] == "revoked 2 token(s) of eve" and e["status"] == 200 for e in revocations)


def test_cli_issues_and_revokes_tokens_of_a_running_service(served) -> None:
    server, data_dir, _ = served
    added = subprocess.run([*PZDRIG, "users", "add", "cli-user", "--role", "viewer", "--expires-in-days", "30",
                            "--data-dir", str(data_dir)], check=True, capture_output=True, text=True).stdout
    assert "expires 20" in added
    first = added.strip().splitlines()[-1]
    second = subprocess.run([*PZDRIG, "users", "token", "cli-user", "--data-dir", str(data_dir)],
                            check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1]
    with client_from(server, "127.0.0.5") as anyone:
        assert [anyone.get("/runs", headers=bearer(t)).status_code for t in (first, second)] == [200, 200]
        listing = subprocess.run([*PZDRIG, "users", "tokens", "cli-user", "--data-dir", str(data_dir)],
                                 check=True, capture_output=True, text=True).stdout.splitlines()
        assert len(listing) == 2 and all("\tactive\t" in line for line in listing)
        first_id = listing[0].split("\t")[0]
        subprocess.run([*PZDRIG, "users", "revoke", "cli-user", "--token-id", first_id, "--data-dir", str(data_dir)],
                       check=True, capture_output=True)
        assert [anyone.get("/runs", headers=bearer(t)).status_code for t in (first, second)] == [401, 200]
        subprocess.run([*PZDRIG, "users", "revoke", "cli-user", "--data-dir", str(data_dir)], check=True,
                       capture_output=True)
        assert anyone.get("/runs", headers=bearer(second)).status_code == 401
    missing = subprocess.run([*PZDRIG, "users", "revoke", "nobody", "--data-dir", str(data_dir)],
                             capture_output=True, text=True)
    assert missing.returncode == 1 and "no user 'nobody'" in missing.stderr


def test_revocation_ends_an_open_event_stream(served) -> None:
    server, _, tokens = served
    with client_from(server, "127.0.0.6", tokens["admin"]) as admin, client_from(server, "127.0.0.6") as anyone:
        issued = admin.post("/users/val/tokens").json()
        lines: list[str] = []
        with anyone.stream("GET", "/events", headers=bearer(issued["token"]), params={"max_seconds": 60}) as stream:
            assert stream.status_code == 200
            revoked_at = None
            for line in stream.iter_lines():
                lines.append(line)
                if revoked_at is None:  # the stream is open (its first line arrived): revoke now
                    assert admin.delete(f"/tokens/{issued['id']}").status_code == 200
                    revoked_at = time.monotonic()
            ended_after_s = time.monotonic() - revoked_at
    assert "event: auth" in lines and any("token revoked or expired" in line for line in lines)
    assert ended_after_s < 30  # ended by the revocation, long before max_seconds


def test_cors_allows_exactly_the_listed_origin(served) -> None:
    server, _, tokens = served
    with client_from(server, "127.0.0.7") as anyone:
        preflight = anyone.options("/runs", headers={"Origin": ORIGIN, "Access-Control-Request-Method": "GET",
                                                     "Access-Control-Request-Headers": "authorization"})
        assert preflight.status_code == 200
        assert preflight.headers["access-control-allow-origin"] == ORIGIN
        simple = anyone.get("/runs", headers={"Origin": ORIGIN, **bearer(tokens["viewer"])})
        assert simple.headers["access-control-allow-origin"] == ORIGIN
        other = anyone.options("/runs", headers={"Origin": "http://evil.example",
                                                 "Access-Control-Request-Method": "GET"})
        assert "access-control-allow-origin" not in other.headers
        assert "access-control-allow-origin" not in anyone.get(
            "/runs", headers={"Origin": "http://evil.example", **bearer(tokens["viewer"])}).headers


def test_cors_is_closed_by_default(api) -> None:
    """The session's service has no ``cors_origins``: no Access-Control header on any answer."""
    assert api.service.settings.cors_origins == []
    preflight = api.client.options("/api/v1/runs", headers={"Origin": ORIGIN, "Access-Control-Request-Method": "GET"})
    assert preflight.status_code == 405
    answers = [preflight, api.client.get("/api/v1/runs", headers={"Origin": ORIGIN, **api.headers("viewer")}),
               api.client.post("/api/v1/rig/reset", headers={"Origin": ORIGIN, **api.headers("operator")})]
    assert all(not any(h.startswith("access-control-") for h in r.headers) for r in answers)


def test_an_old_database_gets_the_token_and_audit_columns(tmp_path: Path) -> None:
    import sqlite3

    from pzdrig.service.storage.db import Database, hash_token

    path = tmp_path / "pzdrig.sqlite3"
    old = sqlite3.connect(path)
    old.executescript(
        "CREATE TABLE users (id INTEGER PRIMARY KEY, name TEXT UNIQUE NOT NULL, role TEXT NOT NULL, "
        "created_at REAL NOT NULL);"
        "CREATE TABLE tokens (id INTEGER PRIMARY KEY, user_id INTEGER NOT NULL REFERENCES users(id), "
        "token_sha256 TEXT UNIQUE NOT NULL, created_at REAL NOT NULL, revoked INTEGER NOT NULL DEFAULT 0);"
        "CREATE TABLE audit (id INTEGER PRIMARY KEY, time_s REAL NOT NULL, user_name TEXT, role TEXT, "
        "method TEXT NOT NULL, path TEXT NOT NULL, status INTEGER NOT NULL, detail TEXT NOT NULL DEFAULT '');")
    old.execute("INSERT INTO users VALUES (1, 'old', 'operator', 0)")
    old.execute("INSERT INTO tokens (user_id, token_sha256, created_at) VALUES (1, ?, 0)", (hash_token("old-token"),))
    old.execute("INSERT INTO audit (time_s, method, path, status) VALUES (0, 'POST', '/api/v1/runs', 202)")
    old.commit()
    old.close()
    db = Database(path)
    try:
        columns = {table: {r["name"] for r in db.query(f"PRAGMA table_info({table})")} for table in ("tokens", "audit")}
        assert {"expires_at", "revoked_at", "revoked_by"} <= columns["tokens"] and "request" in columns["audit"]
        assert db.user_for_token("old-token")["name"] == "old"  # no expiry: still valid
        assert db.audit_entries()[0]["request"] == ""
        assert db.revoke_user_tokens("old", by="admin") == 1 and db.user_for_token("old-token") is None
    finally:
        db.close()
