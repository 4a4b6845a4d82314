"""The audit log: every state-changing call, allowed or refused, with user, role, method, path, status
and the request (secrets redacted, size-bounded); admin-only reading with filters."""

from __future__ import annotations

import time

from pzdrig.service.api.audit import REDACTED, request_record


def entries(api, **params) -> list[dict]:
    response = api.get("/audit", role="admin", params=params)
    assert response.status_code == 200, response.text
    return response.json()


def test_refused_and_allowed_calls_are_audited_with_the_request(api) -> None:
    since = time.time()
    refused = api.post("/dampers", role="operator",
                       json={"id": "pzd-audit", "name": "audited", "api_token": "s3cret-value", "extra": [1]})
    assert refused.status_code == 422
    assert api.post("/dampers", role="operator", json={"id": "pzd-audit", "name": "audited"}).status_code == 201
    assert api.post("/rig/reset", role="viewer").status_code == 403
    assert api.post("/rig/reset", role=None).status_code == 401
    assert api.post("/runs", role="operator", json={"sequence_id": 0}).status_code == 422
    assert api.post("/users", role="admin", json={"name": "audit-user", "role": "viewer"}).status_code == 201
    rows = [e for e in entries(api, since_s=since) if e["path"] in
            ("/api/v1/dampers", "/api/v1/rig/reset", "/api/v1/runs", "/api/v1/users")]
    seen = {(e["path"], e["status"], e["user_name"], e["role"]) for e in rows}
    assert {("/api/v1/dampers", 422, "user-operator", "operator"), ("/api/v1/dampers", 201, "user-operator", "operator"),
            ("/api/v1/rig/reset", 403, "user-viewer", "viewer"), ("/api/v1/rig/reset", 401, None, None),
            ("/api/v1/runs", 422, "user-operator", "operator"), ("/api/v1/users", 201, "user-admin", "admin")} <= seen
    damper_422 = next(e for e in rows if e["path"] == "/api/v1/dampers" and e["status"] == 422)
    assert damper_422["method"] == "POST"
    body = damper_422["request"]["body"]
    assert body == {"id": "pzd-audit", "name": "audited", "api_token": REDACTED, "extra": [1]}
    assert "s3cret-value" not in str(entries(api))
    assert damper_422["request"]["content_type"] == "application/json"
    assert damper_422["request"]["size_bytes"] > 0
    user_row = next(e for e in rows if e["path"] == "/api/v1/users")
    assert user_row["request"]["body"] == {"name": "audit-user", "role": "viewer"}
    assert user_row["detail"] == "user audit-user role viewer"


def test_a_large_body_is_kept_bounded_and_redacted(api) -> None:
    limit = api.service.settings.audit_body_max_bytes
    note = "x" * (2 * limit)
    response = api.post("/dampers", role="operator",
                        json={"password": "hunter2-long", "id": "pzd-big", "name": "big", "note": note})
    assert response.status_code == 422  # no 'password' field: refused, and audited all the same
    row = entries(api, path_prefix="/api/v1/dampers", limit=1)[0]
    assert row["status"] == 422 and row["request"]["body_truncated_at_bytes"] == limit
    assert row["request"]["size_bytes"] > 2 * limit
    assert len(row["request"]["body"]) <= limit
    assert "hunter2" not in row["request"]["body"] and REDACTED in row["request"]["body"]


def test_audit_filters_and_admin_only(api) -> None:
    since = time.time()
    api.post("/rig/estop", role="viewer", json={"reason": "audit filter"})
    api.post("/rig/reset", role="operator")
    api.post("/sequences", role="operator", json={})
    by_user = entries(api, user="user-viewer", since_s=since)
    assert by_user and all(e["user_name"] == "user-viewer" for e in by_user)
    assert any(e["path"] == "/api/v1/rig/estop" and "audit filter" in e["detail"] for e in by_user)
    rig = entries(api, path_prefix="/api/v1/rig/", since_s=since)
    assert {e["path"] for e in rig} == {"/api/v1/rig/estop", "/api/v1/rig/reset"}
    assert all(e["time_s"] >= since for e in entries(api, since_s=since))
    assert entries(api, since_s=time.time() + 3600) == []
    assert len(entries(api, limit=2)) == 2
    for role in ("viewer", "operator", "engineer"):
        assert api.get("/audit", role=role).status_code == 403
    assert api.get("/audit", role="admin", params={"since_s": -1}).status_code == 422


def test_request_record_redacts_query_and_keeps_multipart_as_size() -> None:
    record = request_record(b"token=abc&kind=fx", "multipart/form-data; boundary=x", b"--x\r\n...", 12345, 4096)
    assert '"token": "<redacted>"' in record and '"kind": "fx"' in record
    assert '"body": null' in record and '"size_bytes": 12345' in record
    nested = request_record(b"", "application/json", b'{"a": {"refresh_token": "t", "b": [{"Secret": 1}]}}', 52, 4096)
    assert "<redacted>" in nested and '"t"' not in nested and '"Secret": 1' not in nested
