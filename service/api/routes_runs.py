"""Runs: start (202), list, state/progress, pause/hold/resume/abort, documents, exports, plots, replay."""

from __future__ import annotations

import contextlib
import json
import tempfile
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Depends, HTTPException, Query, Request
from fastapi.responses import FileResponse, JSONResponse, Response, StreamingResponse
from pzdrig.service import exports, plots
from pzdrig.service.api import auth
from pzdrig.service.api.deps import ServiceDep
from pzdrig.service.api.errors import SequenceLimitErrors
from pzdrig.service.api.models import AbortRequest, RunRequest
from pzdrig.service.api.params import LoopKind, RunId, StepFilter
from pzdrig.service.runtime import Service, new_run_id
from pzdrig.service.sequences import Sequence
from pzdrig.service.storage.run_store import read_run_json, run_dir
from starlette.background import BackgroundTask

router = APIRouter(tags=["runs"])


def run_view(service: Service, run_id: str) -> dict[str, Any]:
    row = service.db.get_run(run_id)
    if row is None:
        raise HTTPException(404, f"run '{run_id}' not found")
    live = service.engine.get(run_id) if service.engine else None
    sequence = row.pop("sequence")
    view = {**row, "name": sequence.get("name"), "sample_rate_hz": sequence.get("sample_rate_hz"),
            "step": row["step_index"], "queue_position": service.engine.queue_position(run_id)}
    if live is not None and not live.machine.terminal:
        view.update(state=live.machine.state.value, step=live.step_index, step_index=live.step_index,
                    progress=live.progress, pause_requested=live.pause_requested,
                    samples=live.capture.samples_recorded if live.capture else 0)
    elif live is not None and row["state"] != live.machine.state.value:  # the DB could not record the end
        view.update(state=live.machine.state.value, reason=live.view_reason)
    return view


def existing_run_dir(service: Service, run_id: str) -> Path:
    if service.db.get_run(run_id) is None:
        raise HTTPException(404, f"run '{run_id}' not found")
    directory = run_dir(service.settings.runs_dir, run_id)
    if not directory.is_dir():
        raise HTTPException(409, f"run '{run_id}' has no data yet (it has not started)")
    return directory


@router.post("/runs", status_code=202, response_model=None)
def start_run(body: RunRequest, request: Request, service: ServiceDep,
              principal: auth.Principal = Depends(auth.operator)) -> JSONResponse:
    """Queue a run of an inline sequence or a stored one; answers 202 with the run id."""
    if body.sequence is not None:
        sequence, prefix = body.sequence, "sequence"
    else:
        row = service.db.sequence(body.sequence_id)
        if row is None:
            raise HTTPException(404, f"sequence_id {body.sequence_id} not found")
        sequence, prefix = Sequence.model_validate_json(row["body"]), f"sequence_id={body.sequence_id}"
    errors = service.check_sequence(sequence)
    if errors:
        raise SequenceLimitErrors(errors, prefix)
    run_id = new_run_id()
    service.engine.submit(run_id, sequence, principal.name)
    location = f"/api/v1/runs/{run_id}"
    request.state.audit_detail = f"run {run_id}: {sequence.name}"
    return JSONResponse({"id": run_id, "state": "queued", "location": location}, 202, headers={"Location": location})


@router.get("/runs")
def list_runs(service: ServiceDep, limit: int = Query(100, ge=1, le=1000),
              _: auth.Principal = Depends(auth.viewer)) -> list[dict[str, Any]]:
    return [run_view(service, row["id"]) for row in service.db.list_runs(limit)]


@router.get("/runs/{run_id}")
def get_run(run_id: RunId, service: ServiceDep, _: auth.Principal = Depends(auth.viewer)) -> dict[str, Any]:
    """State, current step and progress (0..1) of a run."""
    return run_view(service, run_id)


def _action(request: Request, service: Service, run_id: str, action: str, **kwargs: Any) -> dict[str, Any]:
    if service.db.get_run(run_id) is None:
        raise HTTPException(404, f"run '{run_id}' not found")
    getattr(service.engine, action)(run_id, **kwargs)
    request.state.audit_detail = f"{action} run {run_id}"
    return {"id": run_id, "requested": action, **run_view(service, run_id)}


@router.post("/runs/{run_id}/pause", status_code=202)
def pause_run(run_id: RunId, request: Request, service: ServiceDep,
              _: auth.Principal = Depends(auth.operator)) -> dict[str, Any]:
    """Pause at the next step boundary."""
    return _action(request, service, run_id, "pause")


@router.post("/runs/{run_id}/hold", status_code=202)
def hold_run(run_id: RunId, request: Request, service: ServiceDep,
             _: auth.Principal = Depends(auth.operator)) -> dict[str, Any]:
    """Hold the actuator now; the interrupted step is discarded and repeated on resume."""
    return _action(request, service, run_id, "hold")


@router.post("/runs/{run_id}/resume", status_code=202)
def resume_run(run_id: RunId, request: Request, service: ServiceDep,
               _: auth.Principal = Depends(auth.operator)) -> dict[str, Any]:
    return _action(request, service, run_id, "resume")


@router.post("/runs/{run_id}/abort", status_code=202)
def abort_run(run_id: RunId, request: Request, service: ServiceDep, body: AbortRequest | None = None,
              _: auth.Principal = Depends(auth.operator)) -> dict[str, Any]:
    return _action(request, service, run_id, "abort", reason=(body or AbortRequest()).reason)


@router.get("/runs/{run_id}/documents")
def run_documents(run_id: RunId, service: ServiceDep, _: auth.Principal = Depends(auth.viewer)) -> dict[str, Any]:
    """The run's bluesky-style documents (run.json)."""
    directory = existing_run_dir(service, run_id)
    try:
        return read_run_json(directory)
    except (FileNotFoundError, json.JSONDecodeError) as exc:
        raise HTTPException(409, str(exc)) from exc


@router.get("/runs/{run_id}/summary")
def run_summary(run_id: RunId, service: ServiceDep, _: auth.Principal = Depends(auth.viewer)) -> list[dict[str, Any]]:
    """Per step: samples, mean voltage, dissipated energy (J), peaks."""
    return exports.loop_summary(exports.export_table(existing_run_dir(service, run_id)))


@router.get("/runs/{run_id}/data.csv", response_class=StreamingResponse)
def export_csv(run_id: RunId, service: ServiceDep, _: auth.Principal = Depends(auth.viewer)) -> StreamingResponse:
    directory = existing_run_dir(service, run_id)
    return StreamingResponse(exports.iter_csv(directory), media_type="text/csv",
                             headers={"Content-Disposition": f'attachment; filename="{run_id}.csv"'})


@router.get("/runs/{run_id}/data.parquet", response_class=Response)
def export_parquet(run_id: RunId, service: ServiceDep, _: auth.Principal = Depends(auth.viewer)) -> Response:
    directory = existing_run_dir(service, run_id)
    return Response(exports.parquet_bytes(directory), media_type="application/vnd.apache.parquet",
                    headers={"Content-Disposition": f'attachment; filename="{run_id}.parquet"'})


@router.get("/runs/{run_id}/data.mf4", response_class=FileResponse)
def export_mf4(run_id: RunId, service: ServiceDep, _: auth.Principal = Depends(auth.viewer)) -> FileResponse:
    directory = existing_run_dir(service, run_id)
    handle = tempfile.NamedTemporaryFile(suffix=".mf4", delete=False)  # noqa: SIM115 - a unique path only, closed at once
    handle.close()
    path = exports.write_mf4(directory, Path(handle.name))
    return FileResponse(path, media_type="application/octet-stream", filename=f"{run_id}.mf4",
                        background=BackgroundTask(path.unlink, missing_ok=True))


@router.get("/runs/{run_id}/plots/loops.png", response_class=Response)
def loop_plot(run_id: RunId, service: ServiceDep, kind: LoopKind = "both",
              step: StepFilter = None, _: auth.Principal = Depends(auth.viewer)) -> Response:
    """F-x and/or F-v loops, one curve per step/voltage (PNG)."""
    directory = existing_run_dir(service, run_id)
    voltages = {}
    with contextlib.suppress(FileNotFoundError, json.JSONDecodeError, KeyError):
        voltages = {s["index"]: s["voltage_v"] for s in read_run_json(directory).get("steps", [])}
    png = plots.loops_png(exports.export_table(directory), kind, title=f"run {run_id}", step_voltages=voltages,
                          steps=step)
    return Response(png, media_type="image/png")


@router.post("/runs/{run_id}/replay", status_code=201)
def replay(run_id: RunId, request: Request, service: ServiceDep,
           principal: auth.Principal = Depends(auth.operator)) -> dict[str, Any]:
    """Replay the run's recorded CAN log into a new capture (a new run id)."""
    from pzdrig.service.replay import replay_run

    existing_run_dir(service, run_id)
    try:
        result = replay_run(service.db, service.settings.runs_dir, run_id, new_run_id(), principal.name,
                            service.settings.flush_period_s)
    except (FileNotFoundError, KeyError, TypeError, ValueError) as exc:
        raise HTTPException(409, f"run '{run_id}' cannot be replayed: {exc}") from exc
    request.state.audit_detail = f"replay {run_id} -> {result['id']}"
    return result
