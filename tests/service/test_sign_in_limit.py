"""SignInLimiter on a fake clock: the moving window, Retry-After, per-client counting, bounded memory."""

from __future__ import annotations

import pytest
from pzdrig.service.api.sign_in_limit import SignInLimiter


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def test_blocks_after_limit_failures_in_the_window_and_frees_when_the_oldest_leaves() -> None:
    clock = FakeClock()
    limiter = SignInLimiter(limit=3, window_s=60, clock=clock)
    for offset in (0.0, 10.0, 20.0):
        assert limiter.retry_after_s("10.0.0.1") == 0
        clock.now = 1000.0 + offset
        limiter.failed("10.0.0.1")
    assert limiter.retry_after_s("10.0.0.1") == 40  # the failure at t=1000 leaves the window at t=1060
    assert limiter.retry_after_s("10.0.0.2") == 0  # another client is not affected
    clock.now = 1059.5
    assert limiter.retry_after_s("10.0.0.1") == 1
    clock.now = 1060.0
    assert limiter.retry_after_s("10.0.0.1") == 0  # two failures left in the window, under the limit
    limiter.failed("10.0.0.1")
    assert limiter.retry_after_s("10.0.0.1") == 10  # oldest now the one at t=1010


def test_failures_older_than_the_window_do_not_count() -> None:
    clock = FakeClock()
    limiter = SignInLimiter(limit=2, window_s=5, clock=clock)
    limiter.failed("c")
    clock.now += 6
    limiter.failed("c")
    assert limiter.retry_after_s("c") == 0


def test_memory_is_bounded_by_max_clients() -> None:
    clock = FakeClock()
    limiter = SignInLimiter(limit=1, window_s=60, max_clients=2, clock=clock)
    for client in ("a", "b", "c"):
        limiter.failed(client)
    assert limiter.retry_after_s("a") == 0  # the stalest client was dropped
    assert limiter.retry_after_s("b") > 0 and limiter.retry_after_s("c") > 0


@pytest.mark.parametrize(("limit", "window_s"), [(0, 60), (3, 0)])
def test_refuses_a_limit_or_window_below_one(limit: int, window_s: int) -> None:
    with pytest.raises(ValueError, match="must be >= 1"):
        SignInLimiter(limit=limit, window_s=window_s)
