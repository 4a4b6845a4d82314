"""VoltageCache: the latest measured amplifier voltage, for readers that must not do serial I/O."""

from __future__ import annotations

import math
import threading
import time


class VoltageCache:
    """The latest measured stack voltage, V, and when it was cached (``time.monotonic()``, s).

    Two threads ask the amplifier (the worker's poll and explicit queries): a measurement is kept
    unless one asked for later is cached already."""

    def __init__(self) -> None:
        self._measured: tuple[float, float] = (math.nan, -math.inf)  # (V, time.monotonic()): one tuple for readers
        self._asked_s = -math.inf
        self._lock = threading.Lock()

    def remember(self, voltage_v: float, asked_s: float) -> float:
        """Cache ``voltage_v`` measured by a query started at ``asked_s`` (monotonic, s); returns it."""
        with self._lock:
            if asked_s >= self._asked_s:
                self._asked_s = asked_s
                self._measured = (float(voltage_v), time.monotonic())
        return voltage_v

    @property
    def voltage_v(self) -> float:
        """Latest measured voltage, V; NaN before the first measurement."""
        return self._measured[0]

    @property
    def age_s(self) -> float:
        """Age of ``voltage_v``, s (inf before the first measurement)."""
        return time.monotonic() - self._measured[1]
