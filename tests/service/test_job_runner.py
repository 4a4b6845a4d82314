"""The job runner in the real service (service.jobs.runner): with one worker, queued identifications run
one at a time in order (their DB timestamps); a queued job is cancelled at once, a running one at its next
progress report; a full queue answers 503 naming the limit and records nothing; jobs a crash (kill -9 of
``pzdrig serve``) or a stop left unfinished are ``failed`` ("service stopped ...") when the service starts."""

from __future__ import annotations

import shutil
import time
from itertools import pairwise
from pathlib import Path

import httpx
import pytest

from tests.service.conftest import ROLES, Api
from tests.service.live import ServeProcess, add_user

pytest.importorskip("pzdrig.identify.jobs")
SAMPLE_RUN = Path(__file__).resolve().parents[2] / "sample_logs" / "characterisation-sim"
if not (SAMPLE_RUN / "run.json").is_file():
    pytest.skip(f"{SAMPLE_RUN} absent (python -m pzdrig.service.tools.record_sample_logs)", allow_module_level=True)
FINAL = {"completed", "failed", "cancelled"}
QUEUE_LIMIT = 2


def service_api(data_dir: Path, **settings):
    """(TestClient context, Service) of a real service on the in-process sim over ``data_dir``."""
    from fastapi.testclient import TestClient
    from pzdrig.service.api.app import create_app
    from pzdrig.service.runtime import Service
    from pzdrig.service.settings import Settings

    service = Service.build(Settings(data_dir=data_dir, sim=True, flush_period_s=0.25,
                                     auth_failure_limit=1_000_000, **settings))
    return TestClient(create_app(service)), service


def import_sample(data_dir: Path) -> str:
    """The sample run in the import folder; its name (an identification source)."""
    target = data_dir / "import" / SAMPLE_RUN.name
    if not target.is_dir():
        shutil.copytree(SAMPLE_RUN, target)
    return SAMPLE_RUN.name


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory: pytest.TempPathFactory):
    data_dir = tmp_path_factory.mktemp("one-worker")
    client, service = service_api(data_dir, job_workers=1, job_queue_limit=QUEUE_LIMIT)
    tokens = {role: service.db.add_user(f"user-{role}", role) for role in ROLES}
    import_sample(data_dir)
    broken = data_dir / "import" / "broken.toml"  # parses, names no [input]: the job fails loading it
    broken.write_text('[format]\nkind = "text"\ncolumns = ["time", "displacement", "force"]\n')
    with client:
        yield Api(client, tokens, service)


def submit(api: Api, source: str = SAMPLE_RUN.name, model: str = "viscous") -> str:
    response = api.post("/identifications", role="engineer", json={"sources": [source], "model": model})
    assert response.status_code == 202, response.text
    return response.json()["id"]


def job(api: Api, job_id: str) -> dict:
    return api.get(f"/identifications/{job_id}").json()


def wait_job(api: Api, job_id: str, states: set[str], timeout_s: float = 300.0) -> dict:
    return api.wait(lambda: (view := job(api, job_id))["state"] in states and view, timeout_s,
                    f"identification {job_id} in {states}")


def test_one_worker_runs_queued_jobs_one_at_a_time_in_order(one_worker: Api) -> None:
    api = one_worker
    ids = [submit(api), submit(api), submit(api, "broken.toml")]
    first = wait_job(api, ids[0], {"running", *FINAL})
    assert first["state"] == "running"
    waiting = [job(api, job_id) for job_id in ids[1:]]
    assert [(w["state"], w["started_at"]) for w in waiting] == [("queued", None), ("queued", None)]
    views = [wait_job(api, job_id, FINAL) for job_id in ids]
    assert [v["state"] for v in views] == ["completed", "completed", "failed"], [v["error"] for v in views]
    assert "import/broken.toml" in views[2]["error"]
    for earlier, later in pairwise(views):  # in submission order, none before the previous ended
        assert earlier["created_at"] <= later["created_at"]
        assert later["started_at"] >= earlier["finished_at"], (earlier, later)
    assert all(v["created_at"] <= v["started_at"] <= v["finished_at"] for v in views)
    assert views[0]["progress"] == 1 and views[0]["controller_export"]["schema"].startswith("pzdrig.controller")


def test_cancel_a_queued_and_a_running_identification(one_worker: Api) -> None:
    api = one_worker
    running_id, queued_id = submit(api), submit(api)
    assert wait_job(api, running_id, {"running", *FINAL})["state"] == "running"
    assert api.post(f"/identifications/{queued_id}/cancel", role="operator").status_code == 403
    queued = api.post(f"/identifications/{queued_id}/cancel", role="engineer")
    assert queued.status_code == 202 and queued.json()["state"] == "cancelled", queued.text
    running = api.post(f"/identifications/{running_id}/cancel", role="engineer")
    assert running.status_code == 202 and running.json()["state"] == "running", running.text
    assert job(api, running_id)["cancel_requested_by"] == "user-engineer"
    stopped = wait_job(api, running_id, FINAL)
    assert stopped["state"] == "cancelled", stopped
    assert stopped["error"] == "cancelled by user-engineer while running"
    assert stopped["started_at"] <= stopped["cancel_requested_at"] <= stopped["finished_at"]
    assert stopped["controller_export"] is None and stopped["result"] is None
    time.sleep(0.5)  # the worker is free now: a cancelled job it took from the queue is not started
    never = job(api, queued_id)
    assert never["state"] == "cancelled" and never["started_at"] is None and never["progress"] == 0
    assert never["error"] == "cancelled by user-engineer before it started"
    again = api.post(f"/identifications/{running_id}/cancel", role="engineer")
    assert again.status_code == 409 and "is cancelled" in again.json()["detail"]
    assert api.post("/identifications/ident-20000101T000000-0000ff/cancel", role="engineer").status_code == 404
    audit = api.get("/audit", role="admin", params={"path_prefix": f"/api/v1/identifications/{running_id}"}).json()
    assert any(a["status"] == 202 and "cancel identification" in a["detail"] for a in audit)


def test_a_full_queue_answers_503_naming_the_limit(one_worker: Api) -> None:
    api = one_worker
    running_id = submit(api)
    assert wait_job(api, running_id, {"running", *FINAL})["state"] == "running"
    queued = [submit(api) for _ in range(QUEUE_LIMIT)]
    before = len(api.get("/identifications").json())
    full = api.post("/identifications", role="engineer", json={"sources": [SAMPLE_RUN.name], "model": "viscous"})
    assert full.status_code == 503, full.text
    assert full.json()["error"] == "unavailable"
    assert f"Settings.job_queue_limit = {QUEUE_LIMIT}" in full.json()["detail"]
    assert len(api.get("/identifications").json()) == before  # no job recorded
    audit = api.get("/audit", role="admin", params={"path_prefix": "/api/v1/identifications", "limit": 1}).json()
    assert audit[0]["status"] == 503
    # a cancelled queued job frees its place at once
    assert api.post(f"/identifications/{queued[0]}/cancel", role="engineer").json()["state"] == "cancelled"
    queued.append(submit(api))
    for job_id in [*queued, running_id]:
        api.post(f"/identifications/{job_id}/cancel", role="engineer")
    wait_job(api, running_id, FINAL)
    assert all(job(api, job_id)["started_at"] is None for job_id in queued)


def test_a_crash_with_a_running_job_leaves_it_failed_at_the_next_start(tmp_path: Path) -> None:
    """kill -9 of ``pzdrig serve`` while an identification runs and another waits: the next start marks both
    failed ("service stopped ..."), re-queues neither, and runs new jobs."""
    config = tmp_path / "pzdrig.toml"
    config.write_text("sim = true\njob_workers = 1\n")
    token = add_user(tmp_path, "eve", "engineer")
    source = import_sample(tmp_path)
    serve = ServeProcess(tmp_path, config)
    headers = {"Authorization": f"Bearer {token}"}
    api_url = f"{serve.url}/api/v1"
    try:
        ids = [httpx.post(f"{api_url}/identifications", headers=headers, timeout=10,
                          json={"sources": [source], "model": "viscous"}).json()["id"] for _ in range(2)]

        def running() -> bool:
            return httpx.get(f"{api_url}/identifications/{ids[0]}", headers=headers, timeout=10).json()["state"] \
                == "running"

        deadline = time.monotonic() + 120
        while not running():
            assert time.monotonic() < deadline, "the first job never ran"
            time.sleep(0.05)
    finally:
        serve.kill9()
    client, service = service_api(tmp_path, job_workers=1)
    with client:
        assert sorted(service.failed_jobs) == sorted(ids)
        rows = [service.db.identification(job_id) for job_id in ids]
        assert [r["state"] for r in rows] == ["failed", "failed"]
        assert all(r["error"] == "service stopped before the job finished" for r in rows)
        assert rows[0]["started_at"] is not None and rows[1]["started_at"] is None
        api = Api(client, {"engineer": token, "viewer": token}, service)
        fresh = submit(api, source)
        assert wait_job(api, fresh, {"running", *FINAL})["state"] in {"running", "completed"}
        assert [service.db.identification(job_id)["state"] for job_id in ids] == ["failed", "failed"]


def test_a_stop_fails_the_running_and_the_queued_job(tmp_path: Path) -> None:
    """``Service.stop`` (the app's lifespan end) with a job running and one queued: both end ``failed`` with
    the reason, and a restarted service runs neither again."""
    source = import_sample(tmp_path)
    client, service = service_api(tmp_path, job_workers=1, job_stop_wait_s=60.0)
    tokens = {"engineer": service.db.add_user("eve", "engineer")}
    tokens["viewer"] = tokens["engineer"]
    with client:
        api = Api(client, tokens, service)
        ids = [submit(api, source), submit(api, source)]
        assert wait_job(api, ids[0], {"running", *FINAL})["state"] == "running"
    from pzdrig.service.storage.db import Database

    db = Database(tmp_path / "pzdrig.sqlite3")
    try:
        rows = [db.identification(job_id) for job_id in ids]
    finally:
        db.close()
    assert [r["state"] for r in rows] == ["failed", "failed"], rows
    assert all(r["error"] == "service stopped before the job finished" for r in rows)
    assert rows[0]["started_at"] is not None and rows[1]["started_at"] is None
    client, service = service_api(tmp_path, job_workers=1)
    with client:
        assert service.failed_jobs == []  # nothing was left for the restart
