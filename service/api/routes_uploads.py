"""``POST /identifications/upload``: an identification from a dataset manifest and its data files sent
with the request (multipart), stored under the job's folder (``<data_dir>/identifications/<job>/upload``)."""

from __future__ import annotations

import json
import re
import shutil
from typing import Annotated, Any

from fastapi import APIRouter, Depends, File, Form, HTTPException, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError
from pzdrig.service.api import auth
from pzdrig.service.api.deps import ServiceDep
from pzdrig.service.api.models import IdentificationIn
from pzdrig.service.api.routes_jobs import launch_job, require_identify
from pzdrig.service.jobs.identification import job_dir
from pzdrig.service.runtime import new_run_id
from pzdrig.service.sources import SourceError, check_manifest_files

router = APIRouter(tags=["identification"])
FILE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}$")
MANIFEST = "manifest.toml"
CHUNK_BYTES = 1 << 20


def _refuse(field: str | tuple, message: str, value: Any = None) -> RequestValidationError:
    loc = ("body", *field) if isinstance(field, tuple) else ("body", field)
    return RequestValidationError([{"loc": loc, "msg": message, "type": "value_error", "input": value}])


def _store(upload: UploadFile, target: Any, limit_bytes: int, field: str | tuple) -> int:
    """Copy ``upload`` to ``target`` in chunks; 422 naming ``field`` past ``limit_bytes``."""
    size = 0
    with open(target, "wb") as out:
        while chunk := upload.file.read(CHUNK_BYTES):
            size += len(chunk)
            if size > limit_bytes:
                raise _refuse(field, f"larger than the limit of {limit_bytes} bytes (Settings.upload_max_bytes)",
                              upload.filename)
            out.write(chunk)
    return size


@router.post("/identifications/upload", status_code=202)
def upload_identification(
    request: Request,
    service: ServiceDep,
    manifest: Annotated[UploadFile, File(description="dataset manifest (TOML); its [[tests]] files name the "
                                                      "uploaded files")],
    files: Annotated[list[UploadFile], File(description="the data files the manifest names (plain names)")],
    model: Annotated[str, Form()] = "auto",
    damper_id: Annotated[str | None, Form()] = None,
    seed: Annotated[int, Form()] = 0,
    principal: auth.Principal = Depends(auth.engineer),
) -> dict[str, Any]:
    """Start an identification on uploaded files (engineer). File names: letters, digits, ``_ . -``,
    no folders; each file at most ``Settings.upload_max_bytes``. Answers 202 like POST /identifications."""
    require_identify()
    try:
        body = IdentificationIn(sources=[MANIFEST], model=model, damper_id=damper_id, seed=seed)
    except ValidationError as exc:
        raise RequestValidationError([{**e, "loc": ("body", *e["loc"])} for e in exc.errors()]) from None
    names = [upload.filename or "" for upload in files]
    for index, name in enumerate(names):
        if not FILE_NAME.match(name) or name == MANIFEST:
            raise _refuse(("files", index), f"file name '{name}' is not a plain name (letters, digits, '_', '.', "
                                            f"'-'; no folders; not '{MANIFEST}')", name)
        if names.index(name) != index:
            raise _refuse(("files", index), f"file name '{name}' is given twice", name)
    job_id = "ident-" + new_run_id()
    folder = job_dir(service.data_dir, job_id) / "upload"
    folder.mkdir(parents=True)
    limit = service.settings.upload_max_bytes
    try:
        sizes = {MANIFEST: _store(manifest, folder / MANIFEST, limit, "manifest")}
        for index, (upload, name) in enumerate(zip(files, names, strict=True)):
            sizes[name] = _store(upload, folder / name, limit, ("files", index))
        try:
            check_manifest_files(0, folder / MANIFEST, folder, "the uploaded files")
        except SourceError as exc:
            raise _refuse("manifest", exc.message, manifest.filename) from None
    except BaseException:
        shutil.rmtree(folder.parent, ignore_errors=True)
        raise
    record = {**json.loads(body.model_dump_json()), "sources": [f"upload:{MANIFEST}"], "uploaded_bytes": sizes}
    try:
        return launch_job(request, service, job_id, body, [folder / MANIFEST], principal, json.dumps(record))
    except HTTPException:  # the job queue is full: no job, no files
        shutil.rmtree(folder.parent, ignore_errors=True)
        raise
