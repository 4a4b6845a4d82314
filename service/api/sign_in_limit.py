"""Rate limit of failed sign-ins (a bearer token that is unknown, revoked or expired) per client.

After ``limit`` failures from one client address within a moving window of ``window_s`` seconds,
that client's requests with a token are answered 429 with ``Retry-After`` until the oldest failure
leaves the window. Successful sign-ins do not count. The counters live in this process's memory: a
restart clears them, and several service processes would count apart. Memory is bounded: at most
``limit`` failure times per client, and at most ``max_clients`` clients (the stalest are dropped).

A moving window of timestamps is a dozen lines; the project's dependency set has no rate limiter.
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable


class SignInLimiter:
    """Failed sign-ins per client key (the client's IP address). Thread-safe."""

    def __init__(self, limit: int, window_s: int, max_clients: int = 100_000,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if limit < 1 or window_s < 1:
            raise ValueError(f"limit ({limit}) and window_s ({window_s}) must be >= 1")
        self.limit = limit
        self.window_s = window_s
        self.max_clients = max_clients
        self._clock = clock
        self._lock = threading.Lock()
        self._failures: OrderedDict[str, deque[float]] = OrderedDict()

    def _recent(self, client: str, now: float) -> deque[float] | None:
        times = self._failures.get(client)
        if times is None:
            return None
        while times and times[0] <= now - self.window_s:
            times.popleft()
        if not times:
            del self._failures[client]
            return None
        return times

    def retry_after_s(self, client: str) -> int:
        """0 if ``client`` may try a token now, else whole seconds (>= 1) until it may again."""
        with self._lock:
            now = self._clock()
            times = self._recent(client, now)
            if times is None or len(times) < self.limit:
                return 0
            return max(1, math.ceil(times[0] + self.window_s - now))

    def failed(self, client: str) -> None:
        """Count one failed sign-in of ``client``."""
        with self._lock:
            now = self._clock()
            times = self._recent(client, now)
            if times is None:
                times = self._failures[client] = deque(maxlen=self.limit)
                while len(self._failures) > self.max_clients:
                    self._failures.popitem(last=False)
            times.append(now)
            self._failures.move_to_end(client)
