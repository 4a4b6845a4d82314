"""Path, query and body ids in their real form: malformed -> 422 naming the field and its limit,
well-formed but unknown -> 404, never a 500."""

from __future__ import annotations

import re

import pytest
from pzdrig.service.api.params import JOB_ID_PATTERN, RUN_ID_PATTERN, SQLITE_INTEGER_MAX
from pzdrig.service.runtime import new_run_id

UNKNOWN_RUN = "20000101T000000-000000"
UNKNOWN_JOB = "ident-20000101T000000-000000"


def test_patterns_match_the_ids_the_service_makes() -> None:
    run_id = new_run_id()
    assert re.fullmatch(RUN_ID_PATTERN.strip("^$"), run_id)
    assert re.fullmatch(JOB_ID_PATTERN.strip("^$"), "ident-" + run_id)  # routes_jobs.start_identification


@pytest.mark.parametrize(("method", "path", "role", "field", "limit"), [
    ("GET", "/sequences/573526370829898547200", "viewer", "sequence_id", SQLITE_INTEGER_MAX),  # issue 10
    ("GET", f"/sequences/{SQLITE_INTEGER_MAX + 1}", "viewer", "sequence_id", SQLITE_INTEGER_MAX),
    ("GET", "/sequences/0", "viewer", "sequence_id", 1),
    ("GET", "/runs/no-such-run", "viewer", "run_id", 22),
    ("GET", "/runs/20000101T000000-ZZZZZZ", "viewer", "run_id", RUN_ID_PATTERN),
    ("POST", "/runs/x/pause", "operator", "run_id", 22),
    ("GET", f"/runs/{UNKNOWN_RUN}/plots/loops.png?kind=xy", "viewer", "kind", "'fx', 'fv' or 'both'"),
    ("GET", f"/runs/{UNKNOWN_RUN}/plots/loops.png?step=200", "viewer", "step[0]", 199),
    ("GET", "/runs?limit=0", "viewer", "limit", 1),
    ("GET", "/identifications/nope", "viewer", "job_id", 28),
    ("GET", f"/identifications/{UNKNOWN_JOB}/plots/report.txt", "viewer", "name", r"^[A-Za-z0-9_-]+\.png$"),
    ("GET", "/dampers/bad%20id", "viewer", "damper_id", r"^[A-Za-z0-9_.-]+$"),
    ("GET", f"/dampers/{'d' * 101}/controller-params", "viewer", "damper_id", 100),
    ("POST", "/sequences/templates/nope", "viewer", "name", None),
])
def test_malformed_parameter_is_422_naming_it(api, method: str, path: str, role: str, field: str, limit) -> None:
    response = api.client.request(method, f"/api/v1{path}", headers=api.headers(role))
    assert response.status_code == 422, response.text
    body = response.json()
    assert body["error"] == "validation_error"
    item = next(i for i in body["detail"] if i["field"] == field)
    assert item["message"].startswith(f"{field}: ")
    if limit is not None:
        assert item["limit"] == limit or str(limit) in str(item["limit"]), item


def test_unknown_template_lists_the_known_ones(api) -> None:
    item = api.post("/sequences/templates/nope", role="viewer").json()["detail"][0]
    assert item["field"] == "name" and "characterisation" in item["limit"] and "frequency-sweep" in item["limit"]


@pytest.mark.parametrize(("method", "path", "role"), [
    ("GET", f"/runs/{UNKNOWN_RUN}", "viewer"), ("POST", f"/runs/{UNKNOWN_RUN}/hold", "operator"),
    ("GET", f"/runs/{UNKNOWN_RUN}/data.csv", "viewer"), ("GET", f"/sequences/{SQLITE_INTEGER_MAX}", "viewer"),
    ("GET", f"/identifications/{UNKNOWN_JOB}", "viewer"), ("GET", f"/identifications/{UNKNOWN_JOB}/plots/c_eq.png", "viewer"),
    ("POST", f"/identifications/{UNKNOWN_JOB}/accept", "engineer"), ("GET", "/dampers/no.such_damper-1", "viewer"),
])
def test_well_formed_unknown_id_is_404(api, method: str, path: str, role: str) -> None:
    response = api.client.request(method, f"/api/v1{path}", headers=api.headers(role))
    assert response.status_code == 404, response.text
    assert response.json()["error"] == "not_found"


@pytest.mark.parametrize(("path", "role", "body", "field", "limit"), [
    ("/runs", "operator", {"sequence_id": SQLITE_INTEGER_MAX + 1}, "sequence_id", SQLITE_INTEGER_MAX),
    ("/runs", "operator", {"sequence_id": 573526370829898547200}, "sequence_id", SQLITE_INTEGER_MAX),
    ("/validations", "engineer", {"identification_id": "ident-../../../../etc/passwd"}, "identification_id",
     JOB_ID_PATTERN),
    ("/identifications", "engineer", {"sources": ["x"], "damper_id": "a b"}, "damper_id", r"^[A-Za-z0-9_.-]+$"),
])
def test_body_ids_are_bounded(api, path: str, role: str, body: dict, field: str, limit) -> None:
    response = api.post(path, role=role, json=body)
    assert response.status_code == 422, response.text
    item = next(i for i in response.json()["detail"] if i["field"] == field)
    assert item["limit"] == limit


def test_big_sequence_id_in_body_is_404_when_in_range(api) -> None:
    assert api.post("/runs", json={"sequence_id": SQLITE_INTEGER_MAX}).status_code == 404
