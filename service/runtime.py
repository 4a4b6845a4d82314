"""The running service: settings + database + rig (+ optional in-process sim) + run engine."""

from __future__ import annotations

import gc
import logging
import platform
import secrets
import socket
import time
from pathlib import Path
from typing import Any

from pzdrig.service.engine.engine import RunEngine
from pzdrig.service.engine.live import LiveHub
from pzdrig.service.jobs.runner import JobRunner
from pzdrig.service.sequences import RigEnvelope, Sequence, check_against_rig, link_sample_rate_limit_hz
from pzdrig.service.settings import Settings
from pzdrig.service.storage.db import Database

from pzdrig import __version__

log = logging.getLogger(__name__)


def freeze_heap() -> None:
    """Import the heavy export modules now, then move every start-up object out of the collector's
    reach (``gc.freeze``): a full collection over the whole heap would otherwise pause all threads,
    CAN reader and heartbeat included, for longer than the rig's 100 ms watchdog."""
    import asammdf  # noqa: F401
    import pzdrig.service.exports  # noqa: F401
    import pzdrig.service.plots  # noqa: F401

    gc.collect()
    gc.freeze()


def new_run_id() -> str:
    return time.strftime("%Y%m%dT%H%M%S", time.gmtime()) + "-" + secrets.token_hex(3)


def run_metadata() -> dict[str, Any]:
    from pzdrig.rig.protocol.dbc import dbc_sha256

    return {"pzdrig_version": __version__, "dbc_sha256": dbc_sha256(), "host": socket.gethostname(),
            "python": platform.python_version()}


class Service:
    """Owns every long-lived part; ``start``/``stop`` are called by the app's lifespan."""

    def __init__(self, settings: Settings, rig: Any = None, sim: Any = None, rig_config: Any = None) -> None:
        self.settings = settings
        self.data_dir = Path(settings.data_dir)
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.settings.runs_dir.mkdir(parents=True, exist_ok=True)
        self.db = Database(settings.database_path)
        self.hub = LiveHub()
        self.jobs = JobRunner(self.db, settings.job_workers, settings.job_queue_limit, settings.job_stop_wait_s)
        self.failed_jobs: list[str] = []  # left queued/running by the last process, failed at start
        self.sim = sim
        self.rig_config = rig_config
        self.rig = rig
        self.engine: RunEngine | None = None
        self.bootstrap_token: str | None = None
        self.interrupted_runs: list[str] = []
        self.started = False

    # construction ------------------------------------------------------------------------------
    @classmethod
    def build(cls, settings: Settings) -> Service:
        """Create the rig from settings: in-process sim (``settings.sim``) or the configured hardware."""
        from pzdrig.rig.config import RigConfig
        from pzdrig.rig.rig import Rig

        sim = None
        if settings.sim:
            from pzdrig.rig.sim import SimulatedRig

            sim = SimulatedRig()
            sim.start()
            config = sim.rig_config()
            if settings.rig:
                config = RigConfig.model_validate({**config.model_dump(), **settings.rig})
        else:
            if not settings.rig.get("amplifier_url"):
                raise SystemExit("no rig configured: set [rig] amplifier_url and [rig.can] in pzdrig.toml "
                                 "(or PZDRIG_RIG__AMPLIFIER_URL), or use --sim")
            config = RigConfig.model_validate(settings.rig)
        return cls(settings, Rig.from_config(config), sim=sim, rig_config=config)

    def start(self) -> None:
        if self.started:
            return
        freeze_heap()  # before the heartbeat runs: the collection pauses every thread
        self.rig.connect()
        self.engine = RunEngine(self.rig, self.db, self.settings.runs_dir, self.hub, run_metadata,
                                flush_period_s=self.settings.flush_period_s,
                                can_log_format=self.settings.can_log_format,
                                live_rate_hz=self.settings.live_sample_rate_hz,
                                voltage_settle_timeout_s=self.settings.voltage_settle_timeout_s,
                                link_sample_rate_hz=self.envelope().sample_rate_hz)
        self.interrupted_runs = self.engine.start()
        self.failed_jobs = self.jobs.start()
        if self.db.user_count() == 0:
            self.bootstrap_token = self.db.add_user("admin", "admin")
        gc.freeze()  # objects made while connecting; no full collection with the heartbeat running
        self.started = True

    def stop(self) -> None:
        if not self.started:
            return
        self.started = False
        self.jobs.request_stop()
        try:
            if self.engine is not None:
                self.engine.shutdown()
        finally:
            try:
                self.rig.close()
            finally:
                try:
                    self.jobs.stop()  # waited for after the rig is safe: a job may take stop_wait_s
                finally:
                    if self.sim is not None:
                        self.sim.stop()
                    self.db.close()

    # sequence checks ---------------------------------------------------------------------------
    def envelope(self) -> RigEnvelope:
        limits = self.rig.limits
        bitrate = None
        if self.rig_config is not None:
            bitrate = getattr(self.rig_config.can, "bitrate", None)
        return RigEnvelope.of_limits(limits, link_sample_rate_limit_hz(bitrate))

    def check_sequence(self, sequence: Sequence):
        return check_against_rig(sequence, self.envelope(), self.settings.max_steps,
                                 self.settings.max_sequence_duration_s)
