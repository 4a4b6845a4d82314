"""Request/response bodies of the API (units in field names)."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator
from pzdrig.service.api.params import (
    DAMPER_ID_MAX_LENGTH,
    DAMPER_ID_PATTERN,
    JOB_ID_LENGTH,
    JOB_ID_PATTERN,
    SQLITE_INTEGER_MAX,
)
from pzdrig.service.sequences import Sequence


class DamperIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    id: str = Field(min_length=1, max_length=DAMPER_ID_MAX_LENGTH, pattern=DAMPER_ID_PATTERN)
    name: str = Field(min_length=1, max_length=200)
    note: str = Field("", max_length=10000)


class SequenceIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    sequence: Sequence


class RunRequest(BaseModel):
    """Either an inline ``sequence`` or a stored ``sequence_id``."""

    model_config = ConfigDict(extra="forbid")
    sequence: Sequence | None = None
    sequence_id: int | None = Field(None, ge=1, le=SQLITE_INTEGER_MAX)

    @model_validator(mode="after")
    def _one_of(self) -> RunRequest:
        if (self.sequence is None) == (self.sequence_id is None):
            raise ValueError("give exactly one of 'sequence' or 'sequence_id'")
        return self


class AbortRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    reason: str = Field("aborted by operator", max_length=500)


class EstopRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    reason: str = Field("e-stop from API", max_length=500)


class Accepted(BaseModel):
    id: str
    state: str
    location: str


class UserIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_.@-]+$")
    role: str = Field(pattern="^(viewer|operator|engineer|admin)$")
    expires_in_days: float | None = Field(None, gt=0, le=3650, description="token lifetime; absent: no expiry")


class TokenIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    expires_in_days: float | None = Field(None, gt=0, le=3650, description="token lifetime; absent: no expiry")


class IdentificationIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    sources: list[str] = Field(min_length=1, max_length=100,
                               description="run ids, or paths relative to the import folder "
                                           "(Settings.import_dir): manifests, folders with manifest.toml, "
                                           "run directories")
    model: str = Field("auto", min_length=1, max_length=50)
    damper_id: str | None = Field(None, min_length=1, max_length=DAMPER_ID_MAX_LENGTH, pattern=DAMPER_ID_PATTERN)
    seed: int = Field(0, ge=0, le=2**31 - 1)


class ValidationIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    identification_id: str = Field(min_length=JOB_ID_LENGTH, max_length=JOB_ID_LENGTH, pattern=JOB_ID_PATTERN)
    scenario: str = Field("seed-fig6", min_length=1, max_length=100)


JSON = dict[str, Any]
