"""The OpenAPI links: each names an operation that exists and a parameter or body field it takes."""

from __future__ import annotations

from pathlib import Path

import pytest
from pzdrig.service.api.app import create_app
from pzdrig.service.api.links import add_links
from pzdrig.service.runtime import Service
from pzdrig.service.settings import Settings


@pytest.fixture
def schema(tmp_path: Path) -> dict:
    service = Service(Settings(data_dir=tmp_path))  # no rig: only the schema is built
    yield create_app(service, manage_lifecycle=False).openapi()
    service.db.close()


def operations(schema: dict) -> dict[str, dict]:
    return {op["operationId"]: op for methods in schema["paths"].values() for op in methods.values()}


def body_fields(schema: dict, operation: dict) -> set[str]:
    reference = operation["requestBody"]["content"]["application/json"]["schema"]["$ref"]
    return set(schema["components"]["schemas"][reference.rsplit("/", 1)[1]]["properties"])


def test_every_link_names_a_real_operation_and_field(schema: dict) -> None:
    by_id = operations(schema)
    links = [link for methods in schema["paths"].values() for op in methods.values()
             for response in op["responses"].values() for link in response.get("links", {}).values()]
    assert len(links) >= 30
    for link in links:
        target = by_id[link["operationId"]]
        for name in link.get("parameters", {}):
            assert name in {p["name"] for p in target.get("parameters", [])}, (link, target["operationId"])
        for name in link.get("requestBody", {}):
            assert name in body_fields(schema, target), link


def test_a_started_run_links_to_its_operations(schema: dict) -> None:
    links = schema["paths"]["/api/v1/runs"]["post"]["responses"]["202"]["links"]
    by_id = operations(schema)
    targets = {by_id[link["operationId"]]["operationId"]: link for link in links.values()}
    pause = next(link for op_id, link in targets.items() if op_id.startswith("pause_run"))
    assert pause["parameters"] == {"run_id": "$response.body#/id"}
    assert not any("events" in op_id for op_id in targets)  # SSE streams are not linked
    listed = schema["paths"]["/api/v1/runs"]["get"]["responses"]["200"]["links"]
    assert {link["parameters"]["run_id"] for link in listed.values()} == {"$response.body#/0/id"}


def test_add_links_is_idempotent(schema: dict) -> None:
    import copy

    assert add_links(copy.deepcopy(schema)) == schema
