"""Identification jobs (identify area) and closed-loop validations (control area), both on the service's
one job runner (``service.jobs.runner``: bounded queue, ``Settings.job_workers``; a full queue is a 503).

Both areas are imported lazily: the service runs before they are installed and answers 503 then.
"""

from __future__ import annotations

import json
from concurrent.futures import CancelledError
from functools import partial
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import Response
from pzdrig.service.api import auth
from pzdrig.service.api.deps import DatabaseDep, JobsDep, ServiceDep
from pzdrig.service.api.job_sources import public_error, source_paths
from pzdrig.service.api.models import IdentificationIn, ValidationIn
from pzdrig.service.api.params import DamperId, JobId, PlotName
from pzdrig.service.jobs.identification import CONTROLLER_FILE, REPORT_FILE, job_dir, run_identification_job
from pzdrig.service.jobs.runner import JobCancelled, JobOutput, JobQueueFull, JobRunnerStopped
from pzdrig.service.jsonable import jsonable
from pzdrig.service.runtime import Service, new_run_id

router = APIRouter(tags=["identification"])


def _view(row: dict[str, Any], service: Service) -> dict[str, Any]:
    directory = job_dir(service.data_dir, row["id"])
    view = dict(row)
    view["request"] = json.loads(row["request"])
    view["result"] = json.loads(row["result"]) if row.get("result") else None
    view["controller_export"] = json.loads(row["controller_export"]) if row.get("controller_export") else None
    view["plots"] = sorted(f"/api/v1/identifications/{row['id']}/plots/{p.name}" for p in directory.glob("*.png"))
    report = directory / REPORT_FILE
    view["report_text"] = report.read_text() if report.is_file() else None
    return view


def unavailable(exc: JobQueueFull | JobRunnerStopped) -> HTTPException:
    """503 naming the queue limit (or that the service is not running jobs)."""
    return HTTPException(503, str(exc))


@router.post("/identifications", status_code=202)
def start_identification(body: IdentificationIn, request: Request, service: ServiceDep,
                         principal: auth.Principal = Depends(auth.engineer)) -> dict[str, Any]:
    """Queue an identification job; follow it with GET (state, progress 0..1). 503 when the job queue holds
    ``Settings.job_queue_limit`` waiting jobs.

    ``sources``: run ids, or paths relative to the import folder (``Settings.import_dir``); anything
    else (absolute, ``..``, a symbolic link out of the folder) is a 422 naming ``sources[i]``."""
    require_identify()
    sources = source_paths(service, body.sources)
    return launch_job(request, service, "ident-" + new_run_id(), body, sources, principal, body.model_dump_json())


def require_identify() -> None:
    """503 unless the identify area is installed."""
    try:
        import pzdrig.identify.jobs  # noqa: F401
    except ImportError as exc:
        raise HTTPException(503, f"identification is not available: {exc}") from exc


def launch_job(request: Request, service: Service, job_id: str, body: IdentificationIn, sources: list[Path],
               principal: auth.Principal, request_json: str) -> dict[str, Any]:
    """Record the job (``request_json`` as its request) and queue it on the job runner."""
    work = partial(run_identification_job, hub=service.hub, data_dir=service.data_dir, sources=sources,
                   model=body.model, seed=body.seed)
    try:
        service.jobs.submit("identification", job_id,
                            lambda: service.db.add_identification(job_id, body.damper_id, request_json, principal.name),
                            work, partial(job_error_text, service))
    except (JobQueueFull, JobRunnerStopped) as exc:
        raise unavailable(exc) from None
    request.state.audit_detail = f"identification {job_id}"
    return {"id": job_id, "state": "queued", "location": f"/api/v1/identifications/{job_id}"}


def job_error_text(service: Service, exc: BaseException) -> str:
    return public_error(service, f"{type(exc).__name__}: {exc}")


@router.get("/identifications")
def list_identifications(service: ServiceDep, _: auth.Principal = Depends(auth.viewer)) -> list[dict[str, Any]]:
    return [_view(row, service) for row in service.db.identifications()]


@router.get("/identifications/{job_id}")
def get_identification(job_id: JobId, service: ServiceDep,
                       _: auth.Principal = Depends(auth.viewer)) -> dict[str, Any]:
    row = service.db.identification(job_id)
    if row is None:
        raise HTTPException(404, f"identification '{job_id}' not found")
    return _view(row, service)


@router.post("/identifications/{job_id}/cancel", status_code=202)
def cancel_identification(job_id: JobId, request: Request, jobs: JobsDep,
                          principal: auth.Principal = Depends(auth.engineer)) -> dict[str, Any]:
    """Cancel an identification: a queued one is ``cancelled`` at once; a running one stops at its next
    progress report (state ``running`` with ``cancel_requested`` until then). 409 for a finished job."""
    found = jobs.cancel("identification", job_id, principal.name)
    if found is None:
        raise HTTPException(404, f"identification '{job_id}' not found")
    if found not in ("queued", "running"):
        raise HTTPException(409, f"identification '{job_id}' is {found}: only a queued or running "
                                 f"identification can be cancelled")
    state = "cancelled" if found == "queued" else "running"
    request.state.audit_detail = f"cancel identification {job_id} (was {found})"
    return {"id": job_id, "state": state, "cancel_requested": True}


@router.get("/identifications/{job_id}/plots/{name}", response_class=Response)
def identification_plot(job_id: JobId, name: PlotName, service: ServiceDep,
                        _: auth.Principal = Depends(auth.viewer)) -> Response:
    path = job_dir(service.data_dir, job_id) / name
    if "/" in name or ".." in name or not path.is_file():
        raise HTTPException(404, f"plot '{name}' of identification '{job_id}' not found")
    return Response(path.read_bytes(), media_type="image/png")


@router.post("/identifications/{job_id}/accept")
def accept_identification(job_id: JobId, request: Request, db: DatabaseDep,
                          principal: auth.Principal = Depends(auth.engineer)) -> dict[str, Any]:
    """Accept a completed identification: its controller export becomes the damper's
    ``controller-params`` (the latest acceptance wins; accepting an older job again rolls back to it).
    409 unless completed with a controller export and a damper_id."""
    row = db.identification(job_id)
    if row is None:
        raise HTTPException(404, f"identification '{job_id}' not found")
    if row["state"] != "completed":
        raise HTTPException(409, f"identification '{job_id}' is {row['state']}: only a completed "
                                 f"identification can be accepted")
    if not row["controller_export"] or row["controller_export"] == "null":
        raise HTTPException(409, f"identification '{job_id}' has no controller export to accept")
    if not row["damper_id"]:
        raise HTTPException(409, f"identification '{job_id}' names no damper_id: nothing to accept it for")
    accepted_at = db.accept_identification(job_id, principal.name)  # again: it becomes the current one
    request.state.audit_detail = f"accepted identification {job_id} for damper {row['damper_id']}"
    return {"id": job_id, "damper_id": row["damper_id"], "accepted_by": principal.name,
            "accepted_at_s": accepted_at, "previously_accepted_by": row["accepted_by"],
            "previously_accepted_at_s": row["accepted_at"]}


@router.get("/dampers/{damper_id}/controller-params", tags=["dampers"])
def controller_params(damper_id: DamperId, db: DatabaseDep,
                      _: auth.Principal = Depends(auth.viewer)) -> dict[str, Any]:
    """The controller export of the damper's latest *accepted* identification
    (``POST /identifications/{job_id}/accept``); 404 while none is accepted."""
    row = db.accepted_identification(damper_id)
    if row is None:
        completed = db.completed_identification_count(damper_id)
        hint = (f"; {completed} completed identification(s) await POST /api/v1/identifications/"
                f"{{job_id}}/accept" if completed else "")
        raise HTTPException(404, f"no accepted identification for damper '{damper_id}'{hint}")
    return {"identification_id": row["id"], "accepted_by": row["accepted_by"],
            "accepted_at_s": row["accepted_at"], "controller_export": json.loads(row["controller_export"])}


@router.post("/validations", tags=["validation"])
def validate(body: ValidationIn, request: Request, service: ServiceDep,
             principal: auth.Principal = Depends(auth.engineer)) -> dict[str, Any]:
    """Closed-loop validation of an identification's controller model on a scenario (control area). It runs
    on the job runner (a row in ``validations``); the request waits for it and answers its report. 503 when
    the job queue is full."""
    path = job_dir(service.data_dir, body.identification_id) / CONTROLLER_FILE
    if not path.is_file():
        raise HTTPException(404, f"identification '{body.identification_id}' has no controller export")
    try:
        from pzdrig.control.validation import run_validation
    except ImportError as exc:
        raise HTTPException(503, f"validation is not available: {exc}") from exc
    job_id = "valid-" + new_run_id()
    try:
        future = service.jobs.submit(
            "validation", job_id,
            lambda: service.db.add_validation(job_id, body.identification_id, body.scenario, principal.name),
            lambda _control: JobOutput(value=run_validation(body.scenario, path)), partial(job_error_text, service))
    except (JobQueueFull, JobRunnerStopped) as exc:
        raise unavailable(exc) from None
    request.state.audit_detail = f"validation {job_id} of {body.identification_id} on {body.scenario}"
    try:
        report = future.result()
    except ValueError as exc:
        raise HTTPException(422, f"scenario '{body.scenario}': {exc}") from exc
    except (FileNotFoundError, RuntimeError) as exc:
        raise HTTPException(409, f"controller export of '{body.identification_id}' is unusable: {exc}") from exc
    except (JobCancelled, CancelledError) as exc:
        raise HTTPException(503, f"validation {job_id} did not run: {exc or 'cancelled'}") from exc
    return jsonable(report)
