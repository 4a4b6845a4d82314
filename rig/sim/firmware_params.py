"""The simulated rig firmware's wire codes (plain ints of the DBC's VAL_ tables), limits and timing."""

from __future__ import annotations

from dataclasses import dataclass

from pzdrig.rig.protocol.enums import FaultAction, RigFaultCode, RigState, SetpointState, WaveformMode

# rig_state, fault codes (bit n of fault_bits), actions and waveform modes: plain ints of the DBC's VAL_ tables
DISABLED, ENABLED_HOLD, RUNNING, RAMPING, FAULT = map(int, (
    RigState.DISABLED, RigState.ENABLED_HOLD, RigState.RUNNING, RigState.RAMPING, RigState.FAULT))
HEARTBEAT_LOST, STROKE_LIMIT, FORCE_LIMIT, VELOCITY_LIMIT, TEMPERATURE_LIMIT = map(int, (
    RigFaultCode.HEARTBEAT_LOST, RigFaultCode.STROKE_LIMIT, RigFaultCode.FORCE_LIMIT, RigFaultCode.VELOCITY_LIMIT,
    RigFaultCode.TEMPERATURE_LIMIT))
SUPPLY_PRESSURE_LOST, ESTOP, SERVO_ERROR, COMMAND_INVALID = map(int, (
    RigFaultCode.SUPPLY_PRESSURE_LOST, RigFaultCode.ESTOP, RigFaultCode.SERVO_ERROR, RigFaultCode.COMMAND_INVALID))
SETPOINT_TIMEOUT, SETPOINT_GAP = map(int, (RigFaultCode.SETPOINT_TIMEOUT, RigFaultCode.SETPOINT_GAP))
ACTION_NONE, ACTION_HOLD, ACTION_RAMP, ACTION_HYDRAULICS_OFF = map(int, (
    FaultAction.NONE, FaultAction.HOLD, FaultAction.RAMP_TO_NEUTRAL, FaultAction.HYDRAULICS_OFF))
MODE_STOP, MODE_SINE, MODE_HOLD, MODE_RAMP_TO_NEUTRAL, MODE_STREAM = map(int, (
    WaveformMode.STOP, WaveformMode.SINE, WaveformMode.HOLD, WaveformMode.RAMP_TO_NEUTRAL, WaveformMode.STREAM))
SP_IDLE, SP_FILLING, SP_PLAYING, SP_DONE, SP_FAULT = map(int, (
    SetpointState.IDLE, SetpointState.FILLING, SetpointState.PLAYING, SetpointState.DONE, SetpointState.FAULT))
# CAN error frame classes (linux/can/error.h)
CAN_ERR_CRTL, CAN_ERR_BUSOFF = 0x004, 0x040


@dataclass
class FirmwareLimits:
    """Limits enforced by the firmware (SI); LIMIT_CONFIG replaces them."""

    stroke_limit_m: float = 0.050
    force_limit_n: float = 25_000.0
    velocity_limit_m_s: float = 0.5
    temperature_limit_c: float = 80.0


@dataclass(frozen=True)
class FirmwareParams:
    """Timing (s), supervision thresholds (SI) and sample-rate limits (Hz) of the firmware."""

    heartbeat_timeout_s: float = 0.100
    status_period_s: float = 0.050
    tick_s: float = 0.001
    supply_pressure_min_pa: float = 150e5
    servo_error_limit_m: float = 0.010
    estop_ramp_velocity_m_s: float = 0.100  # "at the servo's limit" (bounded, documented)
    max_sample_rate_hz: float = 5000.0
    internal_sample_rate_hz: float = 1000.0  # sensor clock before SAMPLE_CONFIG (limit checks)
    setpoint_buffer_points: int = 4096  # the setpoint ring (SETPOINT_STREAM)
    setpoint_status_period_s: float = 0.020
