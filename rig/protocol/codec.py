"""Fast decoders for the high-rate frames, derived from the DBC (no hand-typed layout).

cantools decodes any frame; at 5 kHz its per-frame cost matters, so for messages whose signals are
all byte-aligned little-endian 8/16/32-bit fields this module builds one ``struct.Struct`` and the
scale/offset per signal from the DBC. ``tests/rig/test_codec.py`` checks it equals cantools.
"""

from __future__ import annotations

import struct

import cantools
from pzdrig.rig.protocol.dbc import load_database

WIRE_UNIT_TO_SI = {"": 1.0, "mm": 1e-3, "mm/s": 1e-3, "N": 1.0, "bar": 1e5, "degC": 1.0, "Hz": 1.0, "V": 1.0,
                   "A": 1.0, "us": 1e-6, "ms": 1e-3}
"""Factor from a DBC wire unit to SI (m, m/s, N, Pa, °C, Hz, V, A, s)."""

_STRUCT_CODES = {(8, False): "B", (8, True): "b", (16, False): "H", (16, True): "h", (32, False): "I", (32, True): "i"}


class ByteAlignedDecoder:
    """Decode one DBC message with byte-aligned little-endian signals into SI floats.

    ``decode(data)`` returns a tuple in DBC signal order: raw integer for unit-less scale-1 signals
    (counters), ``raw * scale * si_factor + offset * si_factor`` otherwise.
    """

    def __init__(self, message: cantools.database.can.Message) -> None:
        fmt = "<"
        position_bits = 0
        self.signal_names: tuple[str, ...] = tuple(s.name for s in sorted(message.signals, key=lambda s: s.start))
        factors: list[float] = []
        offsets: list[float] = []
        for signal in sorted(message.signals, key=lambda s: s.start):
            code = _STRUCT_CODES.get((signal.length, signal.is_signed))
            if signal.byte_order != "little_endian" or signal.start % 8 or code is None:
                raise ValueError(f"{message.name}.{signal.name} is not a byte-aligned little-endian 8/16/32-bit signal")
            fmt += "x" * ((signal.start - position_bits) // 8) + code
            position_bits = signal.start + signal.length
            si = WIRE_UNIT_TO_SI[signal.unit or ""]
            factors.append(float(signal.scale) * si)
            offsets.append(float(signal.offset) * si)
        fmt += "x" * ((message.length * 8 - position_bits) // 8)
        self.struct = struct.Struct(fmt)
        self.length = message.length
        self.factors = tuple(factors)
        self.offsets = tuple(offsets)
        self.frame_id = message.frame_id


class SampleDecoder(ByteAlignedDecoder):
    """SAMPLE (0x180) -> ``(counter, displacement_m, velocity_m_s, force_n)``."""

    def __init__(self) -> None:
        message = load_database().get_message_by_name("SAMPLE")
        super().__init__(message)
        if self.signal_names != ("sample_counter", "displacement_mm", "velocity_mm_s", "force_n"):
            raise ValueError(f"SAMPLE layout changed in the DBC: {self.signal_names}")
        if any(self.offsets):
            raise ValueError("SAMPLE signals with an offset are not supported by the fast decoder")
        self._unpack = self.struct.unpack
        _, self._k_displacement, self._k_velocity, self._k_force = self.factors

    def decode(self, data: bytes | bytearray) -> tuple[int, float, float, float]:
        """Decode an 8-byte SAMPLE payload; raises ``struct.error`` on a wrong length."""
        counter, displacement, velocity, force = self._unpack(data)
        return counter, displacement * self._k_displacement, velocity * self._k_velocity, force * self._k_force


class SampleMonitorDecoder(ByteAlignedDecoder):
    """SAMPLE_MONITOR (0x181) -> ``(counter, stack_voltage_v, stack_current_a, displacement_setpoint_m)``."""

    def __init__(self) -> None:
        message = load_database().get_message_by_name("SAMPLE_MONITOR")
        super().__init__(message)
        if self.signal_names != ("sample_counter", "stack_voltage_v", "stack_current_a", "displacement_setpoint_mm"):
            raise ValueError(f"SAMPLE_MONITOR layout changed in the DBC: {self.signal_names}")
        if any(self.offsets):
            raise ValueError("SAMPLE_MONITOR signals with an offset are not supported by the fast decoder")
        self._unpack = self.struct.unpack
        _, self._k_voltage, self._k_current, self._k_setpoint = self.factors

    def decode(self, data: bytes | bytearray) -> tuple[int, float, float, float]:
        """Decode an 8-byte SAMPLE_MONITOR payload; raises ``struct.error`` on a wrong length."""
        counter, voltage, current, setpoint = self._unpack(data)
        return counter, voltage * self._k_voltage, current * self._k_current, setpoint * self._k_setpoint
