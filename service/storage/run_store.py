"""Run directories: ``DATA_DIR/runs/<run_id>/`` with ``run.json``, ``samples/``, ``can.blf``.

``RunJsonWriter`` is a document subscriber: it folds the bluesky-style documents of one run
(``start``, ``descriptor``, ``step``, ``fault``, ``stop``) into ``run.json``, rewritten atomically
and durably (temporary file, fsync, rename, directory fsync) after each document, so the file on
disk is always valid JSON, after a kill -9 or a power cut too. A failed write is a
``StoreWriteError`` naming run.json and the errno text, handed to the writer's ``on_error``.
"""

from __future__ import annotations

import json
import logging
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pzdrig.service.storage.durable import StoreWriteError, write_bytes_durably
from pzdrig.service.storage.segments import read_samples, segment_paths

RUN_JSON = "run.json"
SAMPLES_DIR = "samples"
DISCARDED_DIR = "discarded"

log = logging.getLogger(__name__)


def run_dir(runs_dir: Path, run_id: str) -> Path:
    return runs_dir / run_id


def write_json_atomic(path: Path, payload: dict[str, Any]) -> None:
    """Replace ``path`` by ``payload`` as JSON, durably; ``StoreWriteError`` if the write fails."""
    write_bytes_durably(path, json.dumps(payload, indent=1, default=str).encode(), "run.json")


def read_run_json(directory: Path) -> dict[str, Any]:
    path = directory / RUN_JSON
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no run.json (not a pzdrig run directory)")
    return json.loads(path.read_text())


def read_run_samples(directory: Path):
    """The run's samples as a pyarrow Table (complete segments only)."""
    return read_samples(directory / SAMPLES_DIR)


def discard_segments(directory: Path, names: list[str]) -> None:
    """Move segments of an abandoned step attempt out of the run's data (kept under discarded/)."""
    target = directory / DISCARDED_DIR  # outside samples/, so a dataset scan of samples/ never sees them
    target.mkdir(parents=True, exist_ok=True)
    for name in names:
        source = directory / SAMPLES_DIR / name
        if source.exists():
            shutil.move(str(source), str(target / name))


def current_segment_names(directory: Path) -> set[str]:
    return {path.name for path in segment_paths(directory / SAMPLES_DIR)}


class RunJsonWriter:
    """Subscriber ``(name, doc)`` that keeps ``run.json`` up to date."""

    def __init__(self, directory: Path, on_error: Callable[[BaseException], None] | None = None) -> None:
        self.directory = directory
        self.on_error = on_error  # called with the StoreWriteError of a failed write (else it is raised)
        directory.mkdir(parents=True, exist_ok=True)
        self.payload: dict[str, Any] = {"start": None, "descriptors": [], "steps": [], "faults": [],
                                        "stop": None}

    def __call__(self, name: str, doc: dict[str, Any]) -> None:
        if name == "start":
            self.payload["start"] = doc
        elif name == "descriptor":
            self.payload["descriptors"].append(doc)
        elif name == "step":
            steps = [s for s in self.payload["steps"] if s["index"] != doc["index"]]
            steps.append(doc)
            self.payload["steps"] = sorted(steps, key=lambda s: s["index"])
        elif name == "fault":
            self.payload["faults"].append(doc)
        elif name == "stop":
            self.payload["stop"] = doc
        else:
            return
        try:
            write_json_atomic(self.directory / RUN_JSON, self.payload)
        except StoreWriteError as exc:
            if self.on_error is None:
                raise
            self.on_error(exc)  # the payload keeps the document: the next write that succeeds has it


def mark_interrupted(directory: Path, reason: str, time_s: float) -> None:
    """Give a crashed run's run.json a stop document (exit_status ``interrupted``)."""
    try:
        payload = read_run_json(directory)
    except (FileNotFoundError, json.JSONDecodeError):
        return
    if payload.get("stop") is None:
        start_uid = (payload.get("start") or {}).get("uid")
        payload["stop"] = {"uid": f"{start_uid}-stop", "run_start": start_uid, "time": time_s,
                           "exit_status": "interrupted", "reason": reason}
        try:
            write_json_atomic(directory / RUN_JSON, payload)
        except StoreWriteError as exc:  # the DB row reads interrupted all the same
            log.error("marking %s interrupted: %s", directory, exc)
