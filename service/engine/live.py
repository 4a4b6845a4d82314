"""Live event hub for SSE: thread-safe publish, one bounded asyncio queue per subscriber.

A slow client loses its oldest events (counted in ``dropped``), never blocks the run engine.
"""

from __future__ import annotations

import asyncio
import json
import threading
from collections.abc import Callable


class LiveSubscription:
    def __init__(self, loop: asyncio.AbstractEventLoop, run_id: str | None, maxsize: int) -> None:
        self.loop = loop
        self.run_id = run_id
        self.queue: asyncio.Queue[tuple[str, str]] = asyncio.Queue(maxsize=maxsize)
        self.dropped = 0

    def _put(self, item: tuple[str, str]) -> None:
        if self.queue.full():
            self.queue.get_nowait()
            self.dropped += 1
        self.queue.put_nowait(item)


class LiveHub:
    """Publish ``(event, data)`` from any thread; SSE endpoints subscribe from the event loop."""

    def __init__(self, maxsize: int = 1000) -> None:
        self._lock = threading.Lock()
        self._subscriptions: list[LiveSubscription] = []
        self._maxsize = maxsize

    def subscribe(self, run_id: str | None = None) -> LiveSubscription:
        subscription = LiveSubscription(asyncio.get_running_loop(), run_id, self._maxsize)
        with self._lock:
            self._subscriptions.append(subscription)
        return subscription

    def unsubscribe(self, subscription: LiveSubscription) -> None:
        with self._lock:
            if subscription in self._subscriptions:
                self._subscriptions.remove(subscription)

    def publish(self, event: str, data: dict[str, object]) -> None:
        payload = json.dumps(data, default=str)
        run_id = data.get("run_id")
        with self._lock:
            subscriptions = list(self._subscriptions)
        for subscription in subscriptions:
            if subscription.run_id is not None and run_id is not None and subscription.run_id != run_id:
                continue
            try:
                subscription.loop.call_soon_threadsafe(subscription._put, (event, payload))
            except RuntimeError:  # loop closed
                self.unsubscribe(subscription)

    def document_subscriber(self, run_id: str) -> Callable[[str, dict[str, object]], None]:
        """A run-document subscriber forwarding every document as an SSE event."""

        def forward(name: str, doc: dict[str, object]) -> None:
            self.publish(f"document.{name}", {"run_id": run_id, **doc})

        return forward
