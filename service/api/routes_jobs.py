"""Identification jobs (identify area) and closed-loop validations (control area).

Both areas are imported lazily: the service runs before they are installed and answers 503 then.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import Response

from service.api import auth
from service.api.job_sources import public_error, source_paths
from service.api.models import IdentificationIn, ValidationIn
from service.api.params import DamperId, JobId, PlotName
from service.jsonable import jsonable
from service.runtime import new_run_id
from service.storage.run_store import write_json_atomic

router = APIRouter(tags=["identification"])
log = logging.getLogger(__name__)
CONTROLLER_FILE = "controller.json"


def job_dir(request: Request, job_id: str) -> Path:
    return request.app.state.service.data_dir / "identifications" / job_id


def _run_job(service: Any, job_id: str, body: IdentificationIn, sources: list[Path], directory: Path) -> None:
    db = service.db

    def progress(fraction: float, message: str = "") -> None:
        db.execute("UPDATE identifications SET progress = ? WHERE id = ?", (float(fraction), job_id))
        service.hub.publish("identification", {"id": job_id, "progress": float(fraction), "message": message})

    try:
        from identify.jobs import run_identification

        db.execute("UPDATE identifications SET state = 'running' WHERE id = ?", (job_id,))
        result = run_identification(sources, body.model, service.data_dir, body.seed, progress)
        directory.mkdir(parents=True, exist_ok=True)
        export = jsonable(result.controller_export)
        if export is not None:
            write_json_atomic(directory / CONTROLLER_FILE, export if isinstance(export, dict) else {"export": export})
        for name, content in (getattr(result, "plots", None) or {}).items():
            target = directory / (name if name.endswith(".png") else f"{name}.png")
            target.write_bytes(content if isinstance(content, bytes) else Path(content).read_bytes())
        (directory / "report.txt").write_text(str(getattr(result, "report_text", "")))
        db.execute("UPDATE identifications SET state = 'completed', progress = 1, result = ?, controller_export = ?,"
                   " finished_at = ? WHERE id = ?",
                   (json.dumps(jsonable(result.to_dict()), default=str), json.dumps(export, default=str),
                    time.time(), job_id))
    except Exception as exc:
        log.exception("identification %s failed", job_id)
        db.execute("UPDATE identifications SET state = 'failed', error = ?, finished_at = ? WHERE id = ?",
                   (public_error(service, f"{type(exc).__name__}: {exc}"), time.time(), job_id))


def _view(row: dict[str, Any], request: Request) -> dict[str, Any]:
    directory = job_dir(request, row["id"])
    view = dict(row)
    view["request"] = json.loads(row["request"])
    view["result"] = json.loads(row["result"]) if row.get("result") else None
    view["controller_export"] = json.loads(row["controller_export"]) if row.get("controller_export") else None
    view["plots"] = sorted(f"/api/v1/identifications/{row['id']}/plots/{p.name}" for p in directory.glob("*.png"))
    report = directory / "report.txt"
    view["report_text"] = report.read_text() if report.is_file() else None
    return view


@router.post("/identifications", status_code=202)
def start_identification(body: IdentificationIn, request: Request,
                         principal: auth.Principal = Depends(auth.engineer)) -> dict[str, Any]:
    """Start a background identification job; follow it with GET (progress 0..1).

    ``sources``: run ids, or paths relative to the import folder (``Settings.import_dir``); anything
    else (absolute, ``..``, a symbolic link out of the folder) is a 422 naming ``sources[i]``."""
    service = request.app.state.service
    require_identify()
    sources = source_paths(service, body.sources)
    return launch_job(request, "ident-" + new_run_id(), body, sources, principal, body.model_dump_json())


def require_identify() -> None:
    """503 unless the identify area is installed."""
    try:
        import identify.jobs  # noqa: F401
    except ImportError as exc:
        raise HTTPException(503, f"identification is not available: {exc}") from exc


def launch_job(request: Request, job_id: str, body: IdentificationIn, sources: list[Path],
               principal: auth.Principal, request_json: str) -> dict[str, Any]:
    """Record the job (``request_json`` as its request) and run it on a thread of its own."""
    service = request.app.state.service
    service.db.execute("INSERT INTO identifications (id, damper_id, state, request, created_by, created_at) "
                       "VALUES (?,?,?,?,?,?)", (job_id, body.damper_id, "queued", request_json,
                                               principal.name, time.time()))
    threading.Thread(target=_run_job, args=(service, job_id, body, sources, job_dir(request, job_id)),
                     name=f"identify-{job_id}", daemon=True).start()
    request.state.audit_detail = f"identification {job_id}"
    return {"id": job_id, "state": "queued", "location": f"/api/v1/identifications/{job_id}"}


@router.get("/identifications")
def list_identifications(request: Request, _: auth.Principal = Depends(auth.viewer)) -> list[dict[str, Any]]:
    rows = request.app.state.service.db.query("SELECT * FROM identifications ORDER BY created_at DESC")
    return [_view(row, request) for row in rows]


@router.get("/identifications/{job_id}")
def get_identification(job_id: JobId, request: Request,
                       _: auth.Principal = Depends(auth.viewer)) -> dict[str, Any]:
    row = request.app.state.service.db.query_one("SELECT * FROM identifications WHERE id = ?", (job_id,))
    if row is None:
        raise HTTPException(404, f"identification '{job_id}' not found")
    return _view(row, request)


@router.get("/identifications/{job_id}/plots/{name}", response_class=Response)
def identification_plot(job_id: JobId, name: PlotName, request: Request,
                        _: auth.Principal = Depends(auth.viewer)) -> Response:
    path = job_dir(request, job_id) / name
    if "/" in name or ".." in name or not path.is_file():
        raise HTTPException(404, f"plot '{name}' of identification '{job_id}' not found")
    return Response(path.read_bytes(), media_type="image/png")


@router.post("/identifications/{job_id}/accept")
def accept_identification(job_id: JobId, request: Request,
                          principal: auth.Principal = Depends(auth.engineer)) -> dict[str, Any]:
    """Accept a completed identification: its controller export becomes the damper's
    ``controller-params`` (the latest acceptance wins; accepting an older job again rolls back to it).
    409 unless completed with a controller export and a damper_id."""
    db = request.app.state.service.db
    row = db.query_one("SELECT id, damper_id, state, controller_export, accepted_by, accepted_at "
                       "FROM identifications WHERE id = ?", (job_id,))
    if row is None:
        raise HTTPException(404, f"identification '{job_id}' not found")
    if row["state"] != "completed":
        raise HTTPException(409, f"identification '{job_id}' is {row['state']}: only a completed "
                                 f"identification can be accepted")
    if not row["controller_export"] or row["controller_export"] == "null":
        raise HTTPException(409, f"identification '{job_id}' has no controller export to accept")
    if not row["damper_id"]:
        raise HTTPException(409, f"identification '{job_id}' names no damper_id: nothing to accept it for")
    accepted_at = time.time()  # accepting again (e.g. to roll back to an older job) makes it the current one
    db.execute("UPDATE identifications SET accepted_by = ?, accepted_at = ? WHERE id = ?",
               (principal.name, accepted_at, job_id))
    request.state.audit_detail = f"accepted identification {job_id} for damper {row['damper_id']}"
    return {"id": job_id, "damper_id": row["damper_id"], "accepted_by": principal.name,
            "accepted_at_s": accepted_at, "previously_accepted_by": row["accepted_by"],
            "previously_accepted_at_s": row["accepted_at"]}


@router.get("/dampers/{damper_id}/controller-params", tags=["dampers"])
def controller_params(damper_id: DamperId, request: Request,
                      _: auth.Principal = Depends(auth.viewer)) -> dict[str, Any]:
    """The controller export of the damper's latest *accepted* identification
    (``POST /identifications/{job_id}/accept``); 404 while none is accepted."""
    db = request.app.state.service.db
    row = db.query_one(
        "SELECT id, controller_export, accepted_by, accepted_at FROM identifications WHERE damper_id = ? "
        "AND state = 'completed' AND accepted_at IS NOT NULL AND controller_export IS NOT NULL "
        "ORDER BY accepted_at DESC LIMIT 1", (damper_id,))
    if row is None:
        completed = db.query_one("SELECT COUNT(*) AS n FROM identifications WHERE damper_id = ? "
                                 "AND state = 'completed'", (damper_id,))
        hint = (f"; {completed['n']} completed identification(s) await POST /api/v1/identifications/"
                f"{{job_id}}/accept" if completed and completed["n"] else "")
        raise HTTPException(404, f"no accepted identification for damper '{damper_id}'{hint}")
    return {"identification_id": row["id"], "accepted_by": row["accepted_by"],
            "accepted_at_s": row["accepted_at"], "controller_export": json.loads(row["controller_export"])}


@router.post("/validations", tags=["validation"])
def validate(body: ValidationIn, request: Request, _: auth.Principal = Depends(auth.engineer)) -> dict[str, Any]:
    """Closed-loop validation of an identification's controller model on a scenario (control area)."""
    path = job_dir(request, body.identification_id) / CONTROLLER_FILE
    if not path.is_file():
        raise HTTPException(404, f"identification '{body.identification_id}' has no controller export")
    try:
        from control.validation import run_validation
    except ImportError as exc:
        raise HTTPException(503, f"validation is not available: {exc}") from exc
    try:
        report = run_validation(body.scenario, path)
    except ValueError as exc:
        raise HTTPException(422, f"scenario '{body.scenario}': {exc}") from exc
    except (FileNotFoundError, RuntimeError) as exc:
        raise HTTPException(409, f"controller export of '{body.identification_id}' is unusable: {exc}") from exc
    request.state.audit_detail = f"validation of {body.identification_id} on {body.scenario}"
    return jsonable(report)
