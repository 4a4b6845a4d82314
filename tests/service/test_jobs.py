"""Identification jobs and closed-loop validation through the API (identify and control areas, real)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.service.conftest import TERMINAL

SAMPLE_RUN = Path(__file__).resolve().parents[2] / "sample_logs" / "characterisation-sim"


def imported(api, run: Path) -> str:
    """``run`` copied into the service's import folder; its path relative to that folder (what the API takes)."""
    target = api.service.settings.import_path / run.name
    if not target.is_dir():
        shutil.copytree(run, target)
    return run.name


def broken_manifest(api, name: str = "broken.toml") -> str:
    """A manifest in the import folder that parses but names no [input]: the job fails loading it."""
    path = api.service.settings.import_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('[format]\nkind = "text"\ncolumns = ["time", "displacement", "force"]\n')
    return name


def _completed_job(api, body: dict) -> tuple[str, dict]:
    """POST an identification as the engineer; wait for it; (job id, its view), asserting it completed."""
    response = api.post("/identifications", role="engineer", json=body)
    assert response.status_code == 202, response.text
    job_id = response.json()["id"]
    view = api.wait(lambda: (v := api.get(f"/identifications/{job_id}").json())["state"] in TERMINAL and v,
                    120, "identification finished")
    assert view["state"] == "completed", view["error"]
    return job_id, view


def test_identification_job_export_and_validation(api) -> None:
    pytest.importorskip("pzdrig.identify.jobs")
    if not (SAMPLE_RUN / "run.json").is_file():
        pytest.skip(f"{SAMPLE_RUN} absent (python -m pzdrig.service.tools.record_sample_logs)")
    body = {"sources": [imported(api, SAMPLE_RUN)], "model": "viscous", "damper_id": "pzd-sim-jobs", "seed": 0}
    assert api.post("/identifications", role="operator", json=body).status_code == 403
    job_id, view = _completed_job(api, body)
    assert view["progress"] == 1
    assert view["controller_export"]["schema"].startswith("pzdrig.controller-model/")
    assert view["result"]["model"] and view["report_text"]
    assert len(view["plots"]) >= 1
    png = api.client.get(view["plots"][0], headers=api.headers("viewer"))
    assert png.status_code == 200 and png.content[:4] == b"\x89PNG"
    # completed is not accepted: the damper has no controller parameters yet
    pending = api.get("/dampers/pzd-sim-jobs/controller-params")
    assert pending.status_code == 404 and "no accepted identification for damper 'pzd-sim-jobs'" in pending.text
    assert "/accept" in pending.json()["detail"]
    assert api.post(f"/identifications/{job_id}/accept", role="operator").status_code == 403
    accepted = api.post(f"/identifications/{job_id}/accept", role="engineer")
    assert accepted.status_code == 200, accepted.text
    assert accepted.json()["accepted_by"] == "user-engineer" and accepted.json()["damper_id"] == "pzd-sim-jobs"
    params = api.get("/dampers/pzd-sim-jobs/controller-params").json()
    assert params["identification_id"] == job_id and params["accepted_by"] == "user-engineer"
    assert params["accepted_at_s"] == accepted.json()["accepted_at_s"]
    assert params["controller_export"] == view["controller_export"]
    job = api.get(f"/identifications/{job_id}").json()
    assert job["accepted_by"] == "user-engineer" and job["accepted_at"] == params["accepted_at_s"]
    audit = api.get("/audit", role="admin").json()
    assert any(a["path"] == f"/api/v1/identifications/{job_id}/accept" and a["status"] == 200
               and a["user_name"] == "user-engineer" and job_id in a["detail"] for a in audit)
    assert any(a["path"] == f"/api/v1/identifications/{job_id}/accept" and a["status"] == 403 for a in audit)
    assert api.get("/dampers/unknown-damper/controller-params").status_code == 404
    pytest.importorskip("pzdrig.control.validation")
    report = api.post("/validations", role="engineer", json={"identification_id": job_id, "scenario": "seed-fig6"})
    assert report.status_code == 200, report.text
    assert report.json()["exposure_passive_h"] > 0
    entry = next(a for a in api.get("/audit", role="admin").json() if a["path"] == "/api/v1/validations")
    validation_id = entry["detail"].split()[1]  # "validation valid-... of <job> on <scenario>"
    row = api.service.db.validation(validation_id)  # it ran on the job runner
    assert (row["state"], row["identification_id"], row["scenario"]) == ("completed", job_id, "seed-fig6")
    assert row["created_at"] <= row["started_at"] <= row["finished_at"]
    bad = api.post("/validations", role="engineer", json={"identification_id": job_id, "scenario": "nope"})
    assert bad.status_code == 422 and "nope" in bad.json()["detail"]


LAG_RUN = SAMPLE_RUN.parent / "input-lag-sim"


def test_identification_job_identifies_the_input_lag_from_a_switching_run(api) -> None:
    """An engineer identifies from two runs over the API: the characterisation (levels) and a run whose
    steps switch the voltage during the motion; the export carries the identified input lag."""
    pytest.importorskip("pzdrig.identify.jobs")
    if not ((SAMPLE_RUN / "run.json").is_file() and (LAG_RUN / "run.json").is_file()):
        pytest.skip(f"{SAMPLE_RUN} or {LAG_RUN} absent (python -m pzdrig.service.tools.record_sample_logs)")
    body = {"sources": [imported(api, SAMPLE_RUN), imported(api, LAG_RUN)], "model": "viscous",
            "damper_id": "pzd-sim-lag", "seed": 0}
    _job_id, view = _completed_job(api, body)
    export = view["controller_export"]
    assert export["input_lag_identified"] is True
    fit = export["input_lag_fit"]
    assert len(fit["tests"]) == 7 and fit["ci95_s"][0] <= export["input_lag_s"] <= fit["ci95_s"][1]
    assert 0.002 < export["input_lag_s"] < 0.02  # the simulated stack and amplifier: milliseconds
    assert "input lag tau = " in view["report_text"] and "varying-input test" in view["report_text"]


def test_identification_bad_source_fails_with_reason(api) -> None:
    pytest.importorskip("pzdrig.identify.jobs")
    refused = api.post("/identifications", role="engineer", json={"sources": ["no-such-run"], "model": "viscous"})
    assert refused.status_code == 422 and refused.json()["detail"][0]["field"] == "sources[0]"
    assert "neither a run id" in refused.json()["detail"][0]["message"]
    response = api.post("/identifications", role="engineer", json={"sources": [broken_manifest(api)],
                                                                   "model": "viscous"})
    assert response.status_code == 202, response.text
    job_id = response.json()["id"]
    view = api.wait(lambda: (v := api.get(f"/identifications/{job_id}").json())["state"] in TERMINAL and v,
                    30, "identification finished")
    assert view["state"] == "failed" and "import/broken.toml" in view["error"] and "[input]" in view["error"]
    assert str(api.service.data_dir.resolve()) not in view["error"]  # shown relative to the data dir


def test_accept_refuses_jobs_that_are_not_completed(api) -> None:
    pytest.importorskip("pzdrig.identify.jobs")
    response = api.post("/identifications", role="engineer",
                        json={"sources": [broken_manifest(api)], "model": "viscous", "damper_id": "pzd-accept-failed"})
    job_id = response.json()["id"]
    api.wait(lambda: api.get(f"/identifications/{job_id}").json()["state"] in TERMINAL, 30, "job finished")
    failed = api.post(f"/identifications/{job_id}/accept", role="engineer")
    assert failed.status_code == 409 and "is failed" in failed.json()["detail"]
    # a job still running (its row as the job thread leaves it while it fits)
    api.service.db.add_identification("ident-20000101T000000-00aaaa", "pzd-accept-failed", "{}", None)
    assert api.service.db.start_job("identification", "ident-20000101T000000-00aaaa")
    running = api.post("/identifications/ident-20000101T000000-00aaaa/accept", role="admin")
    assert running.status_code == 409 and "is running" in running.json()["detail"]
    assert api.post("/identifications/ident-20000101T000000-000000/accept", role="engineer").status_code == 404
    assert api.get("/dampers/pzd-accept-failed/controller-params").status_code == 404
    assert api.get("/identifications/ident-20000101T000000-00aaaa").json()["accepted_by"] is None
