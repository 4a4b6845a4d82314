"""The protocol's enumerations, built from the DBC's ``VAL_`` tables (the DBC is the source of truth).

Each enum is an ``IntEnum`` whose members are the DBC labels with their wire values, so code names a
state or fault by its label (``RigState.RUNNING``) and never types the table again.
``tests/rig/test_protocol_enums.py`` ties these enums, and every name the code uses, to the DBC.
"""

from __future__ import annotations

from enum import IntEnum

from pzdrig.rig.protocol.dbc import load_database


def choices_enum(enum_name: str, message_name: str, signal_name: str) -> type[IntEnum]:
    """An ``IntEnum`` of ``message_name.signal_name``'s DBC choices (label -> wire value)."""
    signal = load_database().get_message_by_name(message_name).get_signal_by_name(signal_name)
    if not signal.choices:
        raise ValueError(f"{message_name}.{signal_name} has no VAL_ table in the DBC")
    members = {str(label): int(value) for value, label in sorted(signal.choices.items())}
    return IntEnum(enum_name, members, module=__name__)


def label_of(enum: type[IntEnum], value: int, unknown: str) -> str:
    """The DBC label of a wire ``value``, or ``unknown`` formatted with it (``"STATE_{value}"``)."""
    try:
        return enum(int(value)).name
    except ValueError:
        return unknown.format(value=int(value))


RigState = choices_enum("RigState", "RIG_STATUS", "rig_state")
"""RIG_STATUS.rig_state: DISABLED, ENABLED_HOLD, RUNNING, RAMPING, FAULT."""
RigFaultCode = choices_enum("RigFaultCode", "FAULT", "fault_code")
"""FAULT.fault_code: NONE and the rig controller's fault codes; code n is bit n of fault_bits."""
FaultAction = choices_enum("FaultAction", "FAULT", "fault_action")
"""FAULT.fault_action: what the rig controller did on its own (NONE, HOLD, RAMP_TO_NEUTRAL, HYDRAULICS_OFF)."""
WaveformMode = choices_enum("WaveformMode", "WAVEFORM_CMD", "waveform_mode")
"""WAVEFORM_CMD.waveform_mode."""
HostState = choices_enum("HostState", "HEARTBEAT", "host_state")
"""HEARTBEAT.host_state: IDLE, RUNNING, FAULT."""
SetpointState = choices_enum("SetpointState", "SETPOINT_STATUS", "setpoint_state")
"""SETPOINT_STATUS.setpoint_state: IDLE, FILLING, PLAYING, DONE, FAULT."""

RIG_FAULT_NAMES: dict[int, str] = {code.value: code.name for code in RigFaultCode if code.value}
"""Rig fault code (= bit index in fault_bits) -> label, without NONE."""

__all__ = ["FaultAction", "HostState", "RIG_FAULT_NAMES", "RigFaultCode", "RigState", "SetpointState",
           "WaveformMode",
           "choices_enum", "label_of"]
