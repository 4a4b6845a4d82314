"""bluesky-style run documents and their fan-out to subscribers.

Documents are plain dicts: ``start`` (run metadata), ``descriptor`` (the data keys of the sample
stream), ``step`` (event summary of one sequence step), ``fault`` and ``stop``. A subscriber is a
callable ``(name, doc)``; a failing subscriber is logged and never stops the run.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections.abc import Callable

log = logging.getLogger(__name__)

Subscriber = Callable[[str, dict[str, object]], None]

SAMPLE_DATA_KEYS = {
    "time_s": {"dtype": "number", "units": "s", "source": "rig sample_counter / sample_rate_hz"},
    "sample_counter": {"dtype": "integer", "units": "", "source": "CAN SAMPLE.sample_counter"},
    "displacement_m": {"dtype": "number", "units": "m", "source": "CAN SAMPLE.displacement_mm"},
    "velocity_m_s": {"dtype": "number", "units": "m/s", "source": "CAN SAMPLE.velocity_mm_s"},
    "force_n": {"dtype": "number", "units": "N", "source": "CAN SAMPLE.force_n"},
    "voltage_v": {"dtype": "number", "units": "V", "source": "amplifier MEAS:VOLT? (last value)"},
    "damper_temperature_c": {"dtype": "number", "units": "degC",
                             "source": "CAN RIG_STATUS.damper_temperature_c (last value)"},
    "step": {"dtype": "integer", "units": "", "source": "0-based sequence step index"},
    "stack_voltage_v": {"dtype": "number", "units": "V", "source": "CAN SAMPLE_MONITOR.stack_voltage_v (NaN: off)"},
    "stack_current_a": {"dtype": "number", "units": "A", "source": "CAN SAMPLE_MONITOR.stack_current_a (NaN: off)"},
    "displacement_setpoint_m": {"dtype": "number", "units": "m",
                                "source": "CAN SAMPLE_MONITOR.displacement_setpoint_mm (NaN: off)"},
    "voltage_command_v": {"dtype": "number", "units": "V",
                          "source": "amplifier setpoint in force (the step's voltage_commands)"},
}


def new_uid() -> str:
    return uuid.uuid4().hex


class DocumentRouter:
    """Fan-out of one run's documents to its subscribers, in order, thread-safe."""

    def __init__(self, subscribers: list[Subscriber] | None = None) -> None:
        self._subscribers = list(subscribers or [])
        self._lock = threading.Lock()
        self.start_uid: str | None = None

    def subscribe(self, subscriber: Subscriber) -> None:
        self._subscribers.append(subscriber)

    def emit(self, name: str, doc: dict[str, object]) -> dict[str, object]:
        doc.setdefault("uid", new_uid())
        doc.setdefault("time", time.time())
        if name == "start":
            self.start_uid = doc["uid"]
        elif self.start_uid is not None:
            doc.setdefault("run_start", self.start_uid)
        with self._lock:
            for subscriber in self._subscribers:
                try:
                    subscriber(name, doc)
                except Exception:  # a broken subscriber must not stop the run
                    log.exception("document subscriber %r failed on %s", subscriber, name)
        return doc
