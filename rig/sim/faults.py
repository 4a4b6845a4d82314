"""Run-time fault injection for the simulated rig (thread-safe).

``FaultInjector.set(name, **params)`` switches a fault on (or re-parametrises it), ``clear(name)``
switches it off (``clear()`` clears all), ``active()`` lists what is on. See README.md for each
fault's effect on the wire and the expected safe reaction.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from pzdrig.rig.sim.sensors import CHANNELS

# name -> default parameters (every accepted parameter is listed here)
FAULTS: dict[str, dict[str, Any]] = {
    "drop_frames": {"rate": 1.0, "messages": "sample"},  # probability per frame; "sample" or "all"
    "duplicate_frames": {"rate": 1.0, "messages": "sample"},
    "stall_feedback": {"status": False},  # SAMPLE frames stop (counter keeps running); status too if True
    "error_frames": {"rate_hz": 100.0},  # CAN error frames on the bus
    "bus_off": {},  # the rig controller goes bus-off: sends and receives nothing
    "sensor_spike": {"channel": "force", "value": 10_000.0, "samples": 1},  # one-shot, SI units
    "sensor_dropout": {"channel": "force"},  # channel frozen at its last value
    "amplifier_disconnect": {},  # amplifier silent, output 0 V and OFF
    "supply_pressure_loss": {"pressure_pa": 10e5},  # hydraulic supply falls to this pressure
}
ONE_SHOT = frozenset({"sensor_spike"})


class FaultInjector:
    """Active faults with their parameters; observers are told about every change."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._active: dict[str, dict[str, Any]] = {}
        self._observers: list[Callable[[str, dict[str, Any] | None], None]] = []

    def add_observer(self, callback: Callable[[str, dict[str, Any] | None], None]) -> None:
        """``callback(name, params_or_None)`` on every set/clear."""
        self._observers.append(callback)

    def set(self, name: str, **params: Any) -> dict[str, Any]:
        """Switch fault ``name`` on with ``params`` (defaults from FAULTS). Returns the parameters."""
        if name not in FAULTS:
            raise ValueError(f"unknown fault {name!r}; known: {', '.join(FAULTS)}")
        unknown = set(params) - set(FAULTS[name])
        if unknown:
            raise ValueError(
                f"fault {name!r} has no parameter(s) {sorted(unknown)}; accepted: {sorted(FAULTS[name])}"
            )
        merged = {**FAULTS[name], **params}
        if "rate" in merged and not 0.0 <= float(merged["rate"]) <= 1.0:
            raise ValueError(f"fault {name!r}: rate={merged['rate']} outside 0..1")
        if "messages" in merged and merged["messages"] not in ("sample", "all"):
            raise ValueError(f"fault {name!r}: messages={merged['messages']!r} must be 'sample' or 'all'")
        if "channel" in merged and merged["channel"] not in CHANNELS:
            raise ValueError(f"fault {name!r}: channel={merged['channel']!r} must be one of {CHANNELS}")
        if "samples" in merged and int(merged["samples"]) < 1:
            raise ValueError(f"fault {name!r}: samples={merged['samples']} must be >= 1")
        if "rate_hz" in merged and not 0.0 < float(merged["rate_hz"]) <= 1000.0:
            raise ValueError(f"fault {name!r}: rate_hz={merged['rate_hz']} outside (0, 1000]")
        with self._lock:
            self._active[name] = merged
        for cb in self._observers:
            cb(name, merged)
        return merged

    def clear(self, name: str | None = None) -> None:
        """Switch off ``name`` (all faults if None)."""
        if name is not None and name not in FAULTS:
            raise ValueError(f"unknown fault {name!r}; known: {', '.join(FAULTS)}")
        with self._lock:
            names = list(self._active) if name is None else [name]
            for n in names:
                self._active.pop(n, None)
        for n in names:
            for cb in self._observers:
                cb(n, None)

    def get(self, name: str) -> dict[str, Any] | None:
        with self._lock:
            params = self._active.get(name)
            return dict(params) if params is not None else None

    def take_one_shot(self, name: str) -> dict[str, Any] | None:
        """Return and remove a one-shot fault (e.g. a spike)."""
        with self._lock:
            return self._active.pop(name, None)

    def active(self) -> dict[str, dict[str, Any]]:
        with self._lock:
            return {k: dict(v) for k, v in self._active.items()}
