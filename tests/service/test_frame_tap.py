"""FrameTap (one class): frames reach the run's logger in order, off the caller's thread."""

from __future__ import annotations

import threading
import time

import can
from pzdrig.service.engine.can_log import FrameTap


class Collect(can.Listener):
    def __init__(self) -> None:
        self.ids: list[int] = []
        self.threads: set[str] = set()

    def on_message_received(self, msg: can.Message) -> None:
        self.ids.append(msg.arbitration_id)
        self.threads.add(threading.current_thread().name)


def test_frames_in_order_on_the_log_thread() -> None:
    tap = FrameTap(drain_period_s=0.01)
    try:
        tap.on_message_received(can.Message(arbitration_id=1))  # nothing attached: dropped
        first = Collect()
        tap.attach(first)
        for i in range(2, 1002):
            tap.on_message_received(can.Message(arbitration_id=i))
        time.sleep(0.1)
        assert tap.detach() is first
        assert first.ids == list(range(2, 1002))
        assert first.threads <= {"can-log", threading.current_thread().name} and "can-log" in first.threads
        tap.on_message_received(can.Message(arbitration_id=5000))  # after detach: not logged anywhere
        second = Collect()
        tap.attach(second)
        tap.on_message_received(can.Message(arbitration_id=7))
        tap.detach()
        assert second.ids == [7]
    finally:
        tap.close()
