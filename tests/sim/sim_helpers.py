"""Helpers for the simulated-rig tests: a plain python-can host that speaks the DBC by name."""

from __future__ import annotations

import gc
import threading
import time
from dataclasses import dataclass

import can
from pzdrig.rig.protocol.dbc import load_database


@dataclass
class Frame:
    time_s: float  # frame timestamp (bus time, time.time())
    name: str
    signals: dict
    message: can.Message


class HostBus:
    """A minimal host: sends DBC messages by name, heartbeats on a thread, collects decoded frames."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.db = load_database()
        self._hb_stop = threading.Event()
        self._hb_thread: threading.Thread | None = None

    def send(self, name: str, **signals: float) -> None:
        m = self.db.get_message_by_name(name)
        self.bus.send(can.Message(arbitration_id=m.frame_id, data=m.encode(signals), is_extended_id=False))

    def start_heartbeat(self, period_s: float = 0.02) -> None:
        def run() -> None:
            k = 0
            while not self._hb_stop.wait(period_s):
                self.send("HEARTBEAT", heartbeat_counter=k % 256, host_state=1)
                k += 1

        gc.freeze()  # like the service after connecting: no full collection over the set-up while beating
        self.send("HEARTBEAT", heartbeat_counter=255, host_state=1)
        self._hb_thread = threading.Thread(target=run, daemon=True)
        self._hb_thread.start()

    def stop_heartbeat(self) -> float:
        """Stop heartbeats; returns time.time() after the last one was sent."""
        self._hb_stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join()
        return time.time()

    def decode(self, msg: can.Message) -> Frame | None:
        if msg.is_error_frame:
            return Frame(msg.timestamp, "ERROR_FRAME", {}, msg)
        try:
            m = self.db.get_message_by_frame_id(msg.arbitration_id)
        except KeyError:
            return None
        return Frame(msg.timestamp, m.name, m.decode(bytes(msg.data)), msg)

    def collect(self, seconds: float, until=None) -> list[Frame]:
        frames: list[Frame] = []
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            msg = self.bus.recv(min(left, 0.05))
            if msg is None:
                continue
            frame = self.decode(msg)
            if frame is not None:
                frames.append(frame)
                if until is not None and until(frame):
                    break
        return frames

    def drain(self) -> None:
        while self.bus.recv(0.0) is not None:
            pass

    def enable_and_run(
        self, rate_hz: int = 5000, amplitude_mm: float = 22.0, frequency_hz: float = 1.0, cycles: int = 0
    ) -> None:
        self.send("HYDRAULICS_CMD", hydraulics_enable=1, hydraulics_key=0x5A)
        self.send("SAMPLE_CONFIG", sample_rate_hz=rate_hz, stream_enable=1, monitor_enable=0)
        self.send(
            "WAVEFORM_CMD",
            waveform_mode=1,
            amplitude_mm=amplitude_mm,
            frequency_hz=frequency_hz,
            offset_mm=0,
            cycles=cycles,
        )


def counters(frames: list[Frame]) -> list[int]:
    return [f.signals["sample_counter"] for f in frames if f.name == "SAMPLE"]


def of(frames: list[Frame], name: str) -> list[Frame]:
    return [f for f in frames if f.name == name]
