"""A step's stack-voltage command list played on the step loop, and the record of what was sent.

The step's record wait sleeps ``min(20 ms, seconds_to_next)`` (``Clock.wait``, sub-millisecond on
the host), so each command leaves when it is due (host monotonic ``start_s + time_s``); a wake
later than the next command's successor sends only the latest due one and counts the skipped
ones. Each sent command is marked in the capture (``Capture.command``): its ``time_s`` in the
step's document is the first sample received after the amplifier acknowledged it, exactly where the
samples' ``voltage_command_v`` changes (the stack follows later by the amplifier's own response).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pzdrig.service.engine.capture import Capture


@dataclass
class SentCommand:
    voltage_v: float
    seq: int | None            # the capture's command number (None: no capture)
    fallback_time_s: float | None  # the last sample's time when it was sent (if no sample followed)
    late_s: float              # host time after its due time, s


class CommandPlayer:
    """``commands`` = [(s from ``start_s``, V), ...]; the first was sent before the motion."""

    def __init__(self, commands: list[tuple[float, float]], start_s: float, first: SentCommand) -> None:
        self.commands = commands
        self.start_s = start_s
        self.next_index = 1
        self.skipped = 0
        self.sent: list[SentCommand] = [first]

    def seconds_to_next(self, now_s: float) -> float:
        """Time until the next command is due, s (<= 0: due; inf: none left)."""
        if self.next_index >= len(self.commands):
            return math.inf
        return self.start_s + self.commands[self.next_index][0] - now_s

    def due(self, now_s: float) -> tuple[float, float] | None:
        """The command to send now, (V, s late), marked as taken; None when none is due."""
        latest = None
        while self.next_index < len(self.commands) and self.start_s + self.commands[self.next_index][0] <= now_s:
            if latest is not None:
                self.skipped += 1
            latest = self.next_index
            self.next_index += 1
        if latest is None:
            return None
        return self.commands[latest][1], now_s - (self.start_s + self.commands[latest][0])

    def record(self, command: SentCommand) -> None:
        self.sent.append(command)

    def document(self, capture: Capture | None) -> list[dict[str, float | None]]:
        """Every command sent, ``{"time_s", "voltage_v"}``, times on the samples' clock."""
        out = []
        for command in self.sent:
            time_s = capture.command_time_s(command.seq) if capture is not None and command.seq is not None else None
            out.append({"time_s": command.fallback_time_s if time_s is None else time_s,
                        "voltage_v": command.voltage_v})
        return out

    def timing(self) -> dict[str, float | int]:
        """How late the commands left (host clock) and how many were skipped."""
        late = [command.late_s for command in self.sent[1:]]
        return {"commands_sent": len(self.sent), "commands_skipped": self.skipped,
                "late_max_s": max(late, default=0.0), "late_mean_s": sum(late) / len(late) if late else 0.0}
