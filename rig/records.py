"""Plain records the rig layer hands out: samples, faults, rig status (SI units)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from pzdrig.rig.protocol.enums import RIG_FAULT_NAMES

UNKNOWN_RIG_STATE = "UNKNOWN"
"""``RigStatus.state`` before the first RIG_STATUS frame."""

HOST_FAULT_CODES: tuple[str, ...] = (
    "STROKE_LIMIT", "FORCE_LIMIT", "VELOCITY_LIMIT", "TEMPERATURE_LIMIT", "VOLTAGE_LIMIT", "SUPPLY_PRESSURE_LOW",
    "COUNTER_GAP", "COUNTER_DUPLICATE", "STALE_FEEDBACK", "FRAME_INVALID", "SENSOR_SPIKE", "SENSOR_FROZEN",
    "BUS_ERROR", "READER_DEAD", "HEARTBEAT_DEAD", "AMPLIFIER_LOST", "AMPLIFIER_FAULT", "LISTENER_ERROR", "ESTOP",
    "SETPOINT_STREAM_DEAD", "MONITOR_GAP", "MONITOR_LOST")
"""Codes the host's own checks record (``rig/interlocks.py``); they are not on the wire. MONITOR_GAP is
recorded without a trip (a warning, see ``rig/monitor_watch.py``); every other code trips."""

FaultCode = StrEnum("FaultCode", {name: name for name in (
    *HOST_FAULT_CODES, *(name for name in RIG_FAULT_NAMES.values() if name not in HOST_FAULT_CODES),
    "UNKNOWN_RIG_FAULT")}, module=__name__)
"""Every fault code pzdrig records: the host-side codes, then the rig-side ones from the DBC ``fault_code``
table (``RigFaultCode``), then ``UNKNOWN_RIG_FAULT`` for a code the DBC does not list."""


@dataclass(frozen=True, slots=True)
class Sample:
    """One SAMPLE frame, SI."""

    counter: int  # 0..65535 wrapping, as on the wire
    host_time_s: float  # time.monotonic() at reception
    displacement_m: float
    velocity_m_s: float
    force_n: float
    stack_voltage_v: float = math.nan  # SAMPLE_MONITOR of the same counter; NaN when off or missing
    stack_current_a: float = math.nan
    displacement_setpoint_m: float = math.nan  # the reference the servo follows


@dataclass(frozen=True, slots=True)
class SetpointProgress:
    """Progress of ``Rig.play_setpoints``: the rig's SETPOINT_STATUS and the host's streamer."""

    state: str  # IDLE, FILLING, PLAYING, DONE, FAULT (the rig's setpoint_state)
    points_total: int
    points_sent: int
    points_played: int
    point_period_s: float


@dataclass(frozen=True, slots=True)
class Fault:
    """One recorded fault; ``reason`` names the value and the limit."""

    code: str
    reason: str
    value: float | None
    source: str  # "host" or "rig"
    time_s: float  # time.time()


@dataclass(frozen=True, slots=True)
class RigStatus:
    """Latest RIG_STATUS frame, SI; ``age_s`` is the time since it arrived (inf if none yet)."""

    state: str  # a RigState label (DISABLED, ENABLED_HOLD, RUNNING, RAMPING, FAULT), or UNKNOWN_RIG_STATE
    cycles_done: int
    fault_bits: int
    supply_pressure_pa: float
    damper_temperature_c: float
    age_s: float
