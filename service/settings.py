"""Service settings: ``PZDRIG_*`` environment variables over a TOML file over defaults.

The TOML file is ``$PZDRIG_CONFIG`` if set, else ``<data_dir>/pzdrig.toml`` if present. Nested
values use ``__`` in environment names (``PZDRIG_RIG__AMPLIFIER_URL``). The ``rig`` table is passed
unchanged to ``rig.config.RigConfig`` when the service connects to real hardware.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from pydantic import Field
from pydantic_settings import (
    BaseSettings,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    TomlConfigSettingsSource,
)

DEFAULT_DATA_DIR = Path("pzdrig-data")


def _toml_path() -> Path | None:
    explicit = os.environ.get("PZDRIG_CONFIG")
    if explicit:
        return Path(explicit)
    data_dir = Path(os.environ.get("PZDRIG_DATA_DIR", DEFAULT_DATA_DIR))
    candidate = data_dir / "pzdrig.toml"
    return candidate if candidate.is_file() else None


class Settings(BaseSettings):
    """All knobs of the capture service (SI units unless the name says otherwise)."""

    model_config = SettingsConfigDict(env_prefix="PZDRIG_", env_nested_delimiter="__", extra="ignore")

    data_dir: Path = Field(DEFAULT_DATA_DIR, description="Root of SQLite database and run directories")
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    sim: bool = Field(False, description="Start the in-process simulated rig instead of hardware")
    rig: dict[str, Any] = Field(default_factory=dict, description="RigConfig fields for real hardware")
    flush_period_s: float = Field(0.5, gt=0.0, le=1.0, description="Parquet segment flush period, <= 1 s")
    can_log_format: str = Field("blf", pattern="^(blf|asc)$")
    live_sample_rate_hz: float = Field(20.0, gt=0.0, le=200.0, description="Decimated samples on SSE")
    max_steps: int = Field(200, ge=1, description="Largest accepted sequence (steps)")
    max_sequence_duration_s: float = Field(6 * 3600.0, gt=0.0, description="Longest accepted sequence")
    voltage_settle_timeout_s: float = Field(5.0, gt=0.0)
    temperature_wait_timeout_s: float = Field(600.0, gt=0.0)
    # security (service/README.md, "Security")
    auth_failure_limit: int = Field(10, ge=1, description="Failed sign-ins (bad tokens) per client and window "
                                                          "before 429")
    auth_failure_window_s: int = Field(60, ge=1, le=86400, description="Window of auth_failure_limit, s")
    cors_origins: list[str] = Field(default_factory=list, description="Origins allowed by CORS; empty: closed")
    import_dir: Path | None = Field(None, description="Folder that POST /identifications may read sources from; "
                                                      "default <data_dir>/import")
    audit_body_max_bytes: int = Field(4096, ge=0, le=1_000_000, description="Request body kept per audit entry")
    upload_max_bytes: int = Field(256 * 2**20, ge=1, description="Largest file of POST /identifications/upload")
    # background jobs (identifications, validations): service/README.md, "Jobs"
    job_workers: int = Field(1, ge=1, le=64, description="Jobs run at the same time (worker threads)")
    job_queue_limit: int = Field(16, ge=1, le=10000, description="Jobs waiting for a worker; one more is a 503")
    job_stop_wait_s: float = Field(5.0, ge=0.0, le=600.0, description="How long a stopping service waits for "
                                                                      "running jobs to stop, s")

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        sources: list[PydanticBaseSettingsSource] = [init_settings, env_settings]
        toml_path = _toml_path()
        if toml_path is not None:
            sources.append(TomlConfigSettingsSource(settings_cls, toml_file=toml_path))
        return tuple(sources)

    @property
    def database_path(self) -> Path:
        return self.data_dir / "pzdrig.sqlite3"

    @property
    def runs_dir(self) -> Path:
        return self.data_dir / "runs"

    @property
    def import_path(self) -> Path:
        """The import folder (``import_dir`` or ``<data_dir>/import``)."""
        return self.import_dir if self.import_dir is not None else self.data_dir / "import"
