"""The setpoint schedule of a switching step, and the record of the commands sent.

The engine's wait loop asks ``due(now_s)`` on every wake (at most 20 ms apart, sooner when a switch is
near: ``seconds_to_next``). Setpoint k (k = 0, 1, 2, ...) is due at ``start_s + k * half_period_s``
(host monotonic, s; drift-free), and is the step's voltage for even k, the switch voltage for odd k.
A wake later than a whole half period (never in practice) sends only the latest due setpoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class VoltageSchedule:
    """Alternation between ``step_voltage_v`` and ``switch_voltage_v`` every ``half_period_s`` (s)."""

    step_voltage_v: float
    switch_voltage_v: float
    half_period_s: float
    start_s: float                       # host monotonic time of the sine command, s
    index: int = 0                       # setpoint sent last (0: the step's own voltage)
    commands: list[dict[str, float | None]] = field(default_factory=list)

    def voltage_of(self, index: int) -> float:
        return self.step_voltage_v if index % 2 == 0 else self.switch_voltage_v

    def seconds_to_next(self, now_s: float) -> float:
        """Time until the next setpoint is due, s (<= 0 when it is due)."""
        return self.start_s + (self.index + 1) * self.half_period_s - now_s

    def due(self, now_s: float) -> float | None:
        """The setpoint to send now (and mark it sent), V; None when none is due."""
        latest = math.floor((now_s - self.start_s) / self.half_period_s)
        if latest <= self.index:
            return None
        self.index = latest
        return self.voltage_of(latest)

    def record(self, voltage_v: float, time_s: float | None) -> None:
        """One command as sent: ``time_s`` on the samples' rig clock (None until a sample arrived)."""
        self.commands.append({"time_s": time_s, "voltage_v": voltage_v})
