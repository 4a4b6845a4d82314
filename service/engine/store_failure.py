"""A failed write of a run's store (segment, CAN log, run.json) becomes the run's failure.

Called on the thread that hit the error (segment flush, can-log, or whichever thread emitted a
document). It puts the rig in its safe state at once (actuator to neutral, amplifier 0 V: the
engine may be inside a settling or temperature wait), keeps a ``STORAGE_WRITE`` fault record (run
documents, so run.json has it once a write succeeds again, and the live events), and sets the run's
``failure``: the engine's next check fails the run with that reason (``StoreWriteError``'s message,
e.g. "disk full writing segment ...: No space left on device") and runs its usual exit path.
Only the first error of a run is acted on; later ones (the same full disk) are logged.
"""

from __future__ import annotations

import logging
import threading
import time

from pzdrig.service.engine.live import LiveHub
from pzdrig.service.engine.ports import RigPort
from pzdrig.service.engine.run import ActiveRun

log = logging.getLogger(__name__)

FAULT_CODE = "STORAGE_WRITE"


class StoreFailureHandler:
    """``handler(error)`` for one run."""

    def __init__(self, run: ActiveRun, rig: RigPort, hub: LiveHub) -> None:
        self._run = run
        self._rig = rig
        self._hub = hub
        self._lock = threading.Lock()
        self.error: BaseException | None = None

    def __call__(self, error: BaseException) -> None:
        with self._lock:
            first = self.error is None
            if first:
                self.error = error
        if not first:
            log.error("run %s: further store error: %s", self._run.run_id, error)
            return
        reason = str(error)
        log.error("run %s failed: %s", self._run.run_id, reason)
        if self._run.failure is None:
            self._run.failure = reason
        self._run.wake.set()
        self._run.resume.set()
        self._rig.safe_state(f"run {self._run.run_id}: {reason}")  # never raises
        record = {"code": FAULT_CODE, "reason": reason, "value": getattr(error, "errno", None), "source": "host",
                  "fault_time": time.time()}
        self._hub.publish("fault", {"run_id": self._run.run_id, **record})
        router = self._run.router
        if router is not None:
            router.emit("fault", dict(record))  # run.json may fail again: that call is logged, not repeated
