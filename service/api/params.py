"""Path and query parameters of the API, each in its real form, so a malformed value is a 422 naming
the parameter and a well-formed unknown one a 404.

Run ids are ``service.runtime.new_run_id()`` (UTC ``YYYYmmddTHHMMSS-`` + 6 hex digits), identification
job ids the same behind ``ident-``; integer ids lie within SQLite's signed 64-bit range.
"""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import Path, Query
from pydantic import Field
from pzdrig.service.sequence_templates import TEMPLATES
from pzdrig.service.sequences import MAX_STEPS

RUN_ID_PATTERN = r"^[0-9]{8}T[0-9]{6}-[0-9a-f]{6}$"
JOB_ID_PATTERN = r"^ident-[0-9]{8}T[0-9]{6}-[0-9a-f]{6}$"
DAMPER_ID_PATTERN = r"^[A-Za-z0-9_.-]+$"
PLOT_NAME_PATTERN = r"^[A-Za-z0-9_-]+\.png$"
RUN_ID_LENGTH = 22
JOB_ID_LENGTH = len("ident-") + RUN_ID_LENGTH
DAMPER_ID_MAX_LENGTH = 100
PLOT_NAME_MAX_LENGTH = 100
SQLITE_INTEGER_MAX = 2**63 - 1
"""The largest integer SQLite stores (signed 64 bit); a larger id would overflow, not miss."""

RunId = Annotated[str, Path(min_length=RUN_ID_LENGTH, max_length=RUN_ID_LENGTH, pattern=RUN_ID_PATTERN,
                            description="run id as made by the service, e.g. 20260101T120000-0a1b2c",
                            examples=["20260101T120000-0a1b2c"])]
JobId = Annotated[str, Path(min_length=JOB_ID_LENGTH, max_length=JOB_ID_LENGTH, pattern=JOB_ID_PATTERN,
                            description="identification job id, e.g. ident-20260101T120000-0a1b2c",
                            examples=["ident-20260101T120000-0a1b2c"])]
DamperId = Annotated[str, Path(min_length=1, max_length=DAMPER_ID_MAX_LENGTH, pattern=DAMPER_ID_PATTERN,
                               description="damper id (letters, digits, '_', '.', '-')", examples=["pzd-1"])]
SequenceId = Annotated[int, Path(ge=1, le=SQLITE_INTEGER_MAX, description="stored sequence id")]
PlotName = Annotated[str, Path(min_length=5, max_length=PLOT_NAME_MAX_LENGTH, pattern=PLOT_NAME_PATTERN,
                               description="a plot file of the job, e.g. c_eq.png", examples=["c_eq.png"])]
TemplateName = Literal[tuple(TEMPLATES)]  # type: ignore[valid-type]
"""One of ``service.sequences.TEMPLATES``."""

LoopKind = Literal["fx", "fv", "both"]
StepIndex = Annotated[int, Field(ge=0, le=MAX_STEPS - 1)]
StepFilter = Annotated[list[StepIndex] | None,
                       Query(max_length=MAX_STEPS, description=f"step indices 0..{MAX_STEPS - 1}; all if absent")]
