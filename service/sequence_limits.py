"""What sequence checks share: field limits, the rig's envelope and ``LimitError`` (field + limit)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

VOLTAGE_MIN_V = -20.0
VOLTAGE_MAX_V = 150.0
LINK_SAMPLE_RATE_MAX_HZ = 5000.0  # SAMPLE_CONFIG.sample_rate_hz in the DBC
POINT_PERIOD_S = 1e-3             # streamed setpoints and input timing: one point per millisecond
DWELL_MIN_S = 0.01
"""Shortest time between two stack-voltage commands, s. One command is a serial round trip at
115200 Bd ("VOLT 150.000" + "OK": ~1.4 ms on the wire; a first non-zero setpoint adds "OUTP 1"),
plus the host's scheduling (the step loop wakes at 1 ms) and the amplifier worker's MEAS:VOLT? poll
sharing the line: 10 ms keeps each command on its own grid slot with margin."""
DEFAULT_ACCELERATION_LIMIT_M_S2 = 50.0  # until RigLimits carries acceleration_limit_m_s2
DEFAULT_SERVO_BANDWIDTH_HZ = 25.0       # until RigLimits carries servo_bandwidth_hz
MAX_STREAM_S = 1800.0                   # one streamed step at most, s (1.8 M points)


@dataclass(frozen=True)
class RigEnvelope:
    """The rig limits a sequence is checked against (SI)."""

    stroke_m: float          # largest |displacement| from neutral
    velocity_m_s: float      # largest |velocity|
    sample_rate_hz: float    # largest sample rate the link carries (monitor off)
    acceleration_m_s2: float = DEFAULT_ACCELERATION_LIMIT_M_S2   # largest |acceleration| of a streamed reference
    servo_bandwidth_hz: float = DEFAULT_SERVO_BANDWIDTH_HZ       # highest reference frequency the servo follows
    voltage_min_v: float = VOLTAGE_MIN_V
    voltage_max_v: float = VOLTAGE_MAX_V

    @classmethod
    def of_limits(cls, limits: object, sample_rate_hz: float) -> RigEnvelope:
        """From a ``RigLimits`` (``acceleration_limit_m_s2``/``servo_bandwidth_hz`` when it has them)."""
        return cls(stroke_m=limits.stroke_limit_m, velocity_m_s=limits.velocity_limit_m_s,  # type: ignore[attr-defined]
                   sample_rate_hz=sample_rate_hz,
                   acceleration_m_s2=getattr(limits, "acceleration_limit_m_s2", DEFAULT_ACCELERATION_LIMIT_M_S2),
                   servo_bandwidth_hz=getattr(limits, "servo_bandwidth_hz", DEFAULT_SERVO_BANDWIDTH_HZ),
                   voltage_min_v=getattr(limits, "voltage_min_v", VOLTAGE_MIN_V),
                   voltage_max_v=getattr(limits, "voltage_max_v", VOLTAGE_MAX_V))


class LimitError(ValueError):
    """A sequence value beyond a limit: ``field`` (dotted path), ``limit`` and a message."""

    def __init__(self, field: str, message: str, limit: float | None) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message
        self.limit = limit

    def to_dict(self) -> dict[str, Any]:
        return {"field": self.field, "message": self.message, "limit": self.limit}
