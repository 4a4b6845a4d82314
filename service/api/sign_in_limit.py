"""Rate limit of failed sign-ins (a bearer token that is unknown, revoked or expired) per client.

After ``limit`` failures from one client address within a moving window of ``window_s`` seconds,
that client's requests with a token are answered 429 with ``Retry-After`` until the oldest failure
leaves the window. Successful sign-ins do not count. The counters live in this process's memory
(``limits``' MemoryStorage): a restart clears them, and several service processes would count apart.
"""

from __future__ import annotations

import math
import time

from limits import RateLimitItemPerSecond
from limits.storage import MemoryStorage
from limits.strategies import MovingWindowRateLimiter


class SignInLimiter:
    """Failed sign-ins per client key (the client's IP address)."""

    def __init__(self, limit: int, window_s: int) -> None:
        if limit < 1 or window_s < 1:
            raise ValueError(f"limit ({limit}) and window_s ({window_s}) must be >= 1")
        self.limit = limit
        self.window_s = window_s
        self._item = RateLimitItemPerSecond(limit, window_s)
        self._limiter = MovingWindowRateLimiter(MemoryStorage())

    def retry_after_s(self, client: str) -> int:
        """0 if ``client`` may try a token now, else whole seconds (>= 1) until it may again."""
        if self._limiter.test(self._item, client):
            return 0
        reset_time = self._limiter.get_window_stats(self._item, client).reset_time
        return max(1, math.ceil(reset_time - time.time()))

    def failed(self, client: str) -> None:
        """Count one failed sign-in of ``client``."""
        self._limiter.hit(self._item, client)
