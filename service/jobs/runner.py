"""One bounded job runner for identifications and validations.

A FIFO queue of at most ``queue_limit`` waiting jobs, ``workers`` threads taking them in order, and the
jobs' state in the database (``service.storage.jobs``): ``queued -> running -> completed | failed |
cancelled``. A job's work gets a ``JobControl``; its ``progress`` raises ``JobCancelled`` once the job's
cancellation is requested in the database or the service stops, so a job stops at its next progress
report. At start-up, jobs a crash left queued or running become ``failed`` ("service stopped ..."):
they are not re-queued (their sources may have changed, and a job that crashed the service would crash
it again). ``stop`` fails the jobs still waiting and waits ``stop_wait_s`` for the running ones.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

from pzdrig.service.storage.db import Database

log = logging.getLogger(__name__)
STOPPED_REASON = "service stopped before the job finished"


class JobCancelled(Exception):
    """Raised from ``JobControl.progress`` when the job is cancelled or the service stops."""


class JobQueueFull(Exception):
    """The queue holds ``limit`` waiting jobs already (``Settings.job_queue_limit``)."""

    def __init__(self, limit: int) -> None:
        super().__init__(f"the job queue is full: {limit} job(s) wait already (Settings.job_queue_limit = {limit}); "
                         f"retry when one has started")
        self.limit = limit


class JobRunnerStopped(Exception):
    """The runner is not running (the service is starting or stopping)."""


@dataclass(frozen=True)
class JobOutput:
    """What a finished job leaves: result columns for its row (JSON text) and a value for its Future."""

    columns: dict[str, str | None] = field(default_factory=dict)
    value: Any = None


def default_error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


@dataclass
class Job:
    kind: str  # "identification" or "validation" (service.storage.jobs.JOB_TABLES)
    job_id: str
    work: Callable[[JobControl], JobOutput]
    error_text: Callable[[BaseException], str] = default_error_text  # the failure as stored (no server paths)
    future: Future = field(default_factory=Future)


class JobControl:
    """Given to a job's work: progress reports, which are also where cancellation is observed."""

    def __init__(self, runner: JobRunner, job: Job) -> None:
        self.runner, self.job = runner, job

    def check(self) -> None:
        """Raise JobCancelled if the service stops or the job's cancellation was requested."""
        if self.runner.stopping:
            raise JobCancelled("service stopped")
        if self.runner.db.job_cancel_requested(self.job.kind, self.job.job_id):
            row = self.runner.db.job(self.job.kind, self.job.job_id) or {}
            raise JobCancelled(f"cancelled by {row.get('cancel_requested_by')} while running")

    def progress(self, fraction: float) -> None:
        """Record progress (0..1) after ``check``."""
        self.check()
        self.runner.db.set_job_progress(self.job.kind, self.job.job_id, fraction)


class JobRunner:
    """``workers`` threads over a queue of at most ``queue_limit`` waiting jobs; ``start``/``stop`` with the
    service."""

    def __init__(self, db: Database, workers: int = 1, queue_limit: int = 16, stop_wait_s: float = 5.0) -> None:
        if workers < 1 or queue_limit < 1:
            raise ValueError(f"workers={workers} and queue_limit={queue_limit} must be >= 1")
        self.db, self.workers, self.queue_limit, self.stop_wait_s = db, workers, queue_limit, stop_wait_s
        self.queue: queue.Queue[Job | None] = queue.Queue()
        self.waiting: dict[str, Job] = {}  # job id -> job, queued and not cancelled
        self.lock = threading.Lock()
        self.threads: list[threading.Thread] = []
        self.stopping = False
        self.running = False

    def start(self) -> list[str]:
        """Fail the jobs a crash left unfinished (their ids), then start the workers."""
        failed = self.db.fail_unfinished_jobs(STOPPED_REASON)
        if failed:
            log.warning("jobs left unfinished by the last service process, now failed: %s", ", ".join(failed))
        self.stopping, self.running = False, True
        self.threads = [threading.Thread(target=self.work_loop, name=f"job-worker-{n}", daemon=True)
                        for n in range(self.workers)]
        for thread in self.threads:
            thread.start()
        return failed

    def submit(self, kind: str, job_id: str, record: Callable[[], None], work: Callable[[JobControl], JobOutput],
               error_text: Callable[[BaseException], str] = default_error_text) -> Future:
        """Queue a job: ``record()`` stores its row (state queued), then it waits for a worker. Raises
        JobQueueFull (nothing recorded) or JobRunnerStopped. The Future holds ``JobOutput.value`` or the
        job's exception."""
        job = Job(kind, job_id, work, error_text)
        with self.lock:
            if not self.running or self.stopping:
                raise JobRunnerStopped("the job runner is not running (the service is starting or stopping)")
            if len(self.waiting) >= self.queue_limit:
                raise JobQueueFull(self.queue_limit)
            record()
            self.waiting[job_id] = job
            self.queue.put(job)
        return job.future

    def cancel(self, kind: str, job_id: str, by: str | None) -> str | None:
        """Request a job's cancellation (``service.storage.jobs.JobStore.request_job_cancel``): the state it
        was found in (``queued``: now cancelled; ``running``: stops at its next progress report; a final state:
        nothing done), None if unknown."""
        state = self.db.request_job_cancel(kind, job_id, by)
        if state == "queued":
            with self.lock:
                job = self.waiting.pop(job_id, None)
            if job is not None:
                job.future.cancel()
        return state

    def queued_count(self) -> int:
        with self.lock:
            return len(self.waiting)

    def work_loop(self) -> None:
        while True:
            job = self.queue.get()
            if job is None:
                return
            with self.lock:
                queued, stopping = self.waiting.pop(job.job_id, None) is not None, self.stopping
            if not queued:  # cancelled while queued (its Future is cancelled)
                continue
            if stopping:  # the service stops: stop() fails its row
                job.future.set_exception(JobCancelled("service stopped"))
                continue
            try:
                self.run_job(job)
            except Exception:  # the database closed under a job that outlived stop()
                log.exception("%s job %s: its outcome could not be recorded", job.kind, job.job_id)
                if not job.future.done():
                    job.future.set_exception(JobCancelled("service stopped"))

    def run_job(self, job: Job) -> None:
        if not self.db.start_job(job.kind, job.job_id) or not job.future.set_running_or_notify_cancel():
            job.future.cancel()
            return
        try:
            output = job.work(JobControl(self, job))
        except JobCancelled as exc:
            self.db.finish_job(job.kind, job.job_id, "failed" if self.stopping else "cancelled",
                               STOPPED_REASON if self.stopping else str(exc))
            job.future.set_exception(exc)
        except Exception as exc:
            log.exception("%s job %s failed", job.kind, job.job_id)
            self.db.finish_job(job.kind, job.job_id, "failed", job.error_text(exc))
            job.future.set_exception(exc)
        else:
            self.db.finish_job(job.kind, job.job_id, "completed", **output.columns)
            job.future.set_result(output.value)

    def request_stop(self) -> None:
        """Take no more jobs and ask the running ones to stop (their next progress report raises JobCancelled);
        does not wait."""
        with self.lock:
            self.stopping = True

    def stop(self) -> list[str]:
        """``request_stop``, wait ``stop_wait_s`` for the workers, and fail what is left unfinished in the
        database (its ids)."""
        with self.lock:
            if not self.running:
                return []
            self.stopping, self.running = True, False
            left = list(self.waiting.values())
            self.waiting.clear()
        for _ in self.threads:
            self.queue.put(None)
        for thread in self.threads:
            thread.join(self.stop_wait_s / max(1, len(self.threads)))
        failed = self.db.fail_unfinished_jobs(STOPPED_REASON)
        for job in left:
            job.future.set_exception(JobCancelled("service stopped"))
        return failed
