"""The work of an identification job: ``identify.jobs.run_identification`` on the job runner, its files in
``<data_dir>/identifications/<job>/`` (controller.json, plots, report.txt) and its result columns."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pzdrig.service.engine.live import LiveHub
from pzdrig.service.jobs.runner import JobControl, JobOutput
from pzdrig.service.jsonable import jsonable
from pzdrig.service.storage.run_store import write_json_atomic

CONTROLLER_FILE = "controller.json"
REPORT_FILE = "report.txt"


def job_dir(data_dir: Path, job_id: str) -> Path:
    """The job's folder (uploads, plots, controller export, report)."""
    return Path(data_dir) / "identifications" / job_id


def run_identification_job(control: JobControl, *, hub: LiveHub, data_dir: Path, sources: list[Path], model: str,
                           seed: int) -> JobOutput:
    """Identify ``model`` from ``sources``; progress goes to the job's row and the live events (``identification``),
    and a cancellation stops the fit at its next progress report (JobCancelled)."""
    from pzdrig.identify.jobs import run_identification

    job_id = control.job.job_id

    def progress(fraction: float, message: str = "") -> None:
        control.progress(fraction)
        hub.publish("identification", {"id": job_id, "progress": float(fraction), "message": message})

    result = run_identification(sources, model, data_dir, seed, progress)
    control.check()  # a cancellation after the last progress report still wins
    directory = job_dir(data_dir, job_id)
    directory.mkdir(parents=True, exist_ok=True)
    export = jsonable(result.controller_export)
    if export is not None:
        write_json_atomic(directory / CONTROLLER_FILE, export if isinstance(export, dict) else {"export": export})
    plots: dict[str, Any] = getattr(result, "plots", None) or {}
    for name, content in plots.items():
        target = directory / (name if name.endswith(".png") else f"{name}.png")
        target.write_bytes(content if isinstance(content, bytes) else Path(content).read_bytes())
    (directory / REPORT_FILE).write_text(str(getattr(result, "report_text", "")))
    columns = {"result": json.dumps(jsonable(result.to_dict()), default=str),
               "controller_export": json.dumps(export, default=str)}
    return JobOutput(columns=columns)
