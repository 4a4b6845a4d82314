"""The protocol's enumerations come from the DBC, and the code agrees with the DBC.

Fails when the DBC renames or drops a label the code uses, when a VAL_ table is typed again by hand
somewhere in the code, or when a decoded frame's label differs from the DBC's.
"""

from __future__ import annotations

import ast
from pathlib import Path

import can
import cantools
import pytest
from pzdrig.rig.protocol import enums
from pzdrig.rig.protocol.dbc import DBC_PATH
from pzdrig.rig.records import FaultCode

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("rig", "service", "identify", "control", "pzdrig")
ENUM_SIGNALS = {"RigState": ("RIG_STATUS", "rig_state"), "RigFaultCode": ("FAULT", "fault_code"),
                "FaultAction": ("FAULT", "fault_action"), "WaveformMode": ("WAVEFORM_CMD", "waveform_mode"),
                "HostState": ("HEARTBEAT", "host_state"), "SetpointState": ("SETPOINT_STATUS", "setpoint_state")}


def dbc_choices(message: str, signal: str) -> dict[int, str]:
    """Read the DBC afresh (not through the cached loader the code uses)."""
    database = cantools.database.load_file(str(DBC_PATH))
    return {int(k): str(v) for k, v in database.get_message_by_name(message).get_signal_by_name(signal).choices.items()}


def project_files() -> list[Path]:
    return [p for package in PACKAGES for p in (ROOT / package).rglob("*.py")]


@pytest.mark.parametrize("enum_name", sorted(ENUM_SIGNALS))
def test_enum_equals_the_dbc_table(enum_name: str) -> None:
    enum = getattr(enums, enum_name)
    assert {member.value: member.name for member in enum} == dbc_choices(*ENUM_SIGNALS[enum_name])


def test_every_label_the_code_names_is_in_the_dbc() -> None:
    """``RigState.RUNNING`` / ``RigState["RUNNING"]`` anywhere in the project must be a DBC label."""
    used: list[tuple[str, str, str]] = []
    for path in project_files():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                    and node.value.id in ENUM_SIGNALS and node.attr.isupper():
                used.append((node.value.id, node.attr, str(path.relative_to(ROOT))))
            if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) \
                    and node.value.id in ENUM_SIGNALS and isinstance(node.slice, ast.Constant):
                used.append((node.value.id, str(node.slice.value), str(path.relative_to(ROOT))))
    assert len(used) > 20, "the scan found too few uses: it is broken"
    missing = [(e, label, where) for e, label, where in used if label not in dbc_choices(*ENUM_SIGNALS[e]).values()]
    assert not missing, f"labels the code uses but the DBC does not define: {missing}"


def test_no_vAL_table_is_typed_again_by_hand() -> None:
    """No module but ``rig/protocol/enums.py`` holds a dict or sequence literal of three or more labels of one
    VAL_ table (the five hand-typed copies this replaced)."""
    tables = [set(dbc_choices(*where).values()) - {"NONE"} for where in ENUM_SIGNALS.values()]
    offenders = []
    for path in project_files():
        if path == ROOT / "rig" / "protocol" / "enums.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Dict):
                items = node.values
            elif isinstance(node, (ast.Tuple, ast.List, ast.Set)):
                items = node.elts
            else:
                continue
            strings = {item.value for item in items if isinstance(item, ast.Constant) and isinstance(item.value, str)}
            for table in tables:
                # a literal that only *names* labels to look them up (RigState[name] for name in (...)) is fine;
                # a literal that pairs labels with numbers (a dict of wire values) is a copy
                if len(strings & table) >= 3 and isinstance(node, ast.Dict):
                    offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not offenders, f"hand-typed copies of a DBC VAL_ table: {offenders}"


def test_host_fault_codes_cover_every_rig_fault_code() -> None:
    rig_codes = set(dbc_choices("FAULT", "fault_code").values()) - {"NONE"}
    assert rig_codes <= {code.value for code in FaultCode}


def test_decoded_status_and_fault_frames_carry_the_dbc_labels(channel: str, peer: can.BusABC) -> None:
    """Every rig_state and fault_code value, encoded with cantools and sent by a peer on a real virtual bus,
    reaches the driver's handlers as the DBC label."""
    import queue

    from pzdrig.rig.drivers.actuator import HydraulicActuator
    from pzdrig.rig.link.can_link import CanLink

    database = cantools.database.load_file(str(DBC_PATH))
    link = CanLink({"interface": "virtual", "channel": channel})
    link.open()
    actuator = HydraulicActuator(link)
    statuses: queue.Queue = queue.Queue()
    faults: queue.Queue = queue.Queue()
    actuator.on_status = statuses.put
    actuator.on_rig_fault = faults.put
    try:
        status = database.get_message_by_name("RIG_STATUS")
        for value, label in dbc_choices("RIG_STATUS", "rig_state").items():
            data = status.encode({"rig_state": value, "cycles_done": 0, "fault_bits": 0, "supply_pressure_bar": 200,
                                  "damper_temperature_c": 40}, strict=False)
            peer.send(can.Message(arbitration_id=status.frame_id, data=data, is_extended_id=False))
            assert statuses.get(timeout=2.0).state == label
        fault = database.get_message_by_name("FAULT")
        actions = dbc_choices("FAULT", "fault_action")
        for value, label in dbc_choices("FAULT", "fault_code").items():
            if value == 0:
                continue
            action = value % len(actions)
            data = fault.encode({"fault_code": value, "fault_action": action, "fault_bits": 1 << value,
                                 "fault_value": 1.0}, strict=False)
            peer.send(can.Message(arbitration_id=fault.frame_id, data=data, is_extended_id=False))
            frame = faults.get(timeout=2.0)
            assert (frame.code, frame.name, frame.action) == (value, label, actions[action])
    finally:
        link.close()


def test_setpoint_stream_codes_are_the_contracts() -> None:
    """Issue 12's wire values: waveform_mode 4 STREAM, fault codes 10/11, the setpoint states."""
    assert int(enums.WaveformMode.STREAM) == 4
    assert (int(enums.RigFaultCode.SETPOINT_TIMEOUT), int(enums.RigFaultCode.SETPOINT_GAP)) == (10, 11)
    assert [s.name for s in enums.SetpointState] == ["IDLE", "FILLING", "PLAYING", "DONE", "FAULT"]
    assert {"SETPOINT_TIMEOUT", "SETPOINT_GAP"} <= {code.value for code in FaultCode}
