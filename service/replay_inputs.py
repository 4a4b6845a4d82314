"""What a CAN-log replay adds to the SAMPLE frames, as the live capture has it: the monitor and the command.

``MonitorJoin``: SAMPLE_MONITOR frames (decoded with the rig's own ``SampleMonitorDecoder``) joined to
the SAMPLE of the same counter exactly as the rig's actuator does live: the last monitor frame is
kept, a SAMPLE whose counter differs from it gets NaN stack voltage, current and setpoint (the
monitor off, or its frame missing); a monitor frame of the wrong length is skipped (the previous one
stays), as live.

``SampleClock``: a sample's ``time_s`` as ``Capture`` computes it (unwrapped 16-bit counter from the
first sample's value, / sample rate), so a command's ``time_s`` can be compared before the sample
goes into the capture.

``CommandsInForce``: the stack-voltage setpoint in force at a sample's ``time_s``, from the step's
document. Live, a command's ``time_s`` in ``voltage_commands`` is the first sample that carried it
(``Capture.command_time_s``), so the command in force is the last one with ``time_s <= t`` (exact). The
first command was set before the motion, so it is in force before its listed time too. A step without
``voltage_commands`` (a sine at constant voltage) has ``voltage_v`` throughout. Limit: a
``voltage_switch`` step lists the last sample *before* each switch was sent (not the first after it):
there the switch is taken from the next sample on, which can lead the live column by the amplifier's
reply time (a few samples).
"""

from __future__ import annotations

import bisect
import math
import struct
from typing import Any

from pzdrig.rig.protocol.codec import SampleMonitorDecoder
from pzdrig.service.sequences import SequenceStep

COUNTER_MODULO = 1 << 16
NAN = math.nan
NO_MONITOR = (NAN, NAN, NAN)


class MonitorJoin:
    """``on_frame(data)`` for each SAMPLE_MONITOR; ``values(counter)`` -> (V, A, m) or NaNs."""

    def __init__(self) -> None:
        self.decoder = SampleMonitorDecoder()
        self.frame_id = self.decoder.frame_id
        self.last: tuple[int, float, float, float] | None = None
        self.frames = 0
        self.invalid = 0
        self.missing = 0  # SAMPLEs that came without their monitor frame (off or lost)

    def on_frame(self, data: bytes | bytearray) -> None:
        try:
            self.last = self.decoder.decode(data)
        except struct.error:
            self.invalid += 1
            return
        self.frames += 1

    def values(self, counter: int) -> tuple[float, float, float]:
        last = self.last
        if last is not None and last[0] == counter:
            return last[1], last[2], last[3]
        self.missing += 1
        return NO_MONITOR


class SampleClock:
    """``time_s(counter)``: the ``time_s`` ``Capture.on_sample`` gives that sample (duplicates: the same)."""

    def __init__(self, sample_rate_hz: float) -> None:
        self.sample_rate_hz = sample_rate_hz
        self._last: int | None = None
        self._unwrapped = 0

    def time_s(self, counter: int) -> float:
        if self._last is None:
            self._unwrapped = counter
        else:
            self._unwrapped += (counter - self._last) % COUNTER_MODULO
        self._last = counter
        return self._unwrapped / self.sample_rate_hz


class CommandsInForce:
    """``at(time_s)``: the setpoint in force (V); see the module docstring."""

    def __init__(self, times_s: list[float], voltages_v: list[float]) -> None:
        if len(times_s) != len(voltages_v) or not voltages_v:
            raise ValueError(f"{len(times_s)} command times for {len(voltages_v)} voltages (need >= 1 each)")
        self.times_s = times_s
        self.voltages_v = voltages_v

    @classmethod
    def for_step(cls, step: SequenceStep, document: dict[str, Any] | None) -> CommandsInForce:
        """From the source run's step document (its ``voltage_commands``), else the step's ``voltage_v``."""
        commands = (document or {}).get("voltage_commands") or []
        if not commands:
            return cls([-math.inf], [float(step.voltage_v)])
        # the first was set before the motion; a command without a time (no sample after it) never took effect
        timed = [(-math.inf, float(commands[0]["voltage_v"]))]
        shift = step.voltage_switch is not None  # listed at the sample before the switch: in force after it
        for command in commands[1:]:
            if command.get("time_s") is None:
                continue
            time_s = float(command["time_s"])
            timed.append((math.nextafter(time_s, math.inf) if shift else time_s, float(command["voltage_v"])))
        return cls([t for t, _ in timed], [v for _, v in timed])

    def at(self, time_s: float) -> float:
        return self.voltages_v[bisect.bisect_right(self.times_s, time_s) - 1]
