"""HydraulicActuator: the rig controller's servo-hydraulic actuator, in SI units.

It speaks only to a ``CanLink`` (never to ``can.Bus``): commands go out as DBC messages, feedback
(SAMPLE, SAMPLE_MONITOR, RIG_STATUS, SETPOINT_STATUS, FAULT) comes in on the link's reader thread and
is handed, decoded to SI, to the handlers set by the owner (the ``Rig`` facade, whose interlocks check it).

SAMPLE_MONITOR comes just before the SAMPLE of the same counter: the last one is cached and joined to
the SAMPLE on its counter. While the monitor is on (armed by the first monitor frame after
``configure_sampling(..., monitor_enable=True)``), a SAMPLE without its monitor frame gets NaN monitor
values and ``on_monitor_gap(counter, missing_in_a_row)`` is called.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can
from pzdrig.rig.link.can_link import CanLink
from pzdrig.rig.protocol.codec import WIRE_UNIT_TO_SI, SampleDecoder, SampleMonitorDecoder
from pzdrig.rig.protocol.dbc import ESTOP_MAGIC, HYDRAULICS_ENABLE_KEY
from pzdrig.rig.protocol.enums import (
    FaultAction,
    RigFaultCode,
    RigState,
    SetpointState,
    WaveformMode,
    label_of,
)

MODE_STOP, MODE_SINE, MODE_HOLD, MODE_RAMP_TO_NEUTRAL, MODE_STREAM = (
    int(WaveformMode.STOP), int(WaveformMode.SINE), int(WaveformMode.HOLD), int(WaveformMode.RAMP_TO_NEUTRAL),
    int(WaveformMode.STREAM))
ESTOP_SOURCE_HOST, ESTOP_SOURCE_INTERLOCK = 0, 1
POINTS_PER_FRAME = 3
"""SETPOINT_STREAM carries 1…3 points."""
NAN = math.nan

SampleHandler = Callable[[int, float, float, float, float, float, float, float], None]
"""``handler(counter, host_time_s, displacement_m, velocity_m_s, force_n, stack_voltage_v, stack_current_a,
displacement_setpoint_m)``; the last three are NaN without a monitor frame for that counter."""


@dataclass(frozen=True, slots=True)
class SetpointStatusFrame:
    """One decoded SETPOINT_STATUS."""

    state: str  # a SetpointState label (IDLE, FILLING, PLAYING, DONE, FAULT)
    buffer_free: int  # points
    points_played: int
    last_counter: int  # of the last accepted SETPOINT_STREAM frame, 255 after a reset
    host_time_s: float


@dataclass(frozen=True, slots=True)
class StatusFrame:
    """One decoded RIG_STATUS, SI."""

    state: str
    cycles_done: int
    fault_bits: int
    supply_pressure_pa: float
    damper_temperature_c: float
    host_time_s: float


@dataclass(frozen=True, slots=True)
class RigFaultFrame:
    """One decoded FAULT frame; ``value`` in the wire unit of the fault (mm, N, mm/s, degC, bar)."""

    code: int
    name: str
    action: str
    fault_bits: int
    value: float
    host_time_s: float


def _check_range(name: str, value: float, low: float, high: float, unit: str) -> None:
    if not (low <= value <= high):  # also refuses NaN
        raise ValueError(f"{name} = {value} {unit} is outside {low}…{high} {unit}")


class HydraulicActuator:
    """Commands and feedback of the rig controller, SI units in and out."""

    def __init__(self, link: CanLink) -> None:
        self._link = link
        db = link.database
        self._waveform = db.get_message_by_name("WAVEFORM_CMD")
        self._sample_decoder = SampleDecoder()
        self._status_message = db.get_message_by_name("RIG_STATUS")
        self._fault_message = db.get_message_by_name("FAULT")
        self._setpoint_status_message = db.get_message_by_name("SETPOINT_STATUS")
        self._setpoint_stream = db.get_message_by_name("SETPOINT_STREAM")
        self._monitor_decoder = SampleMonitorDecoder()
        self._monitor: tuple[int, float, float, float] | None = None
        self.monitor_enabled = False
        self._monitor_armed = False
        self._monitor_missing = 0
        self.monitor_gaps = 0
        """SAMPLE frames that came without their SAMPLE_MONITOR frame while the monitor was on."""
        self.on_sample: SampleHandler | None = None
        self.on_setpoint_status: Callable[[SetpointStatusFrame], None] | None = None
        self.on_monitor_gap: Callable[[int, int], None] | None = None
        self.latest_setpoint_status: SetpointStatusFrame | None = None
        self.on_status: Callable[[StatusFrame], None] | None = None
        self.on_rig_fault: Callable[[RigFaultFrame], None] | None = None
        self.on_invalid_frame: Callable[[str], None] | None = None
        self.latest_status: StatusFrame | None = None
        # stop commands are pre-encoded (cantools, once): a trip sends them without encoding work
        self._estop_frames = {source: link.encode("ESTOP", {"estop_magic": ESTOP_MAGIC, "estop_source": source})
                              for source in (ESTOP_SOURCE_HOST, ESTOP_SOURCE_INTERLOCK)}
        self._mode_frames = {mode: link.encode("WAVEFORM_CMD", {"waveform_mode": mode, "amplitude_mm": 0,
                                                                "frequency_hz": 0, "offset_mm": 0, "cycles": 0})
                             for mode in (MODE_STOP, MODE_HOLD, MODE_RAMP_TO_NEUTRAL, MODE_STREAM)}
        link.subscribe(self._sample_decoder.frame_id, self._handle_sample)
        link.subscribe(self._status_message.frame_id, self._handle_status)
        link.subscribe(self._fault_message.frame_id, self._handle_fault)
        link.subscribe(self._monitor_decoder.frame_id, self._handle_monitor)
        link.subscribe(self._setpoint_status_message.frame_id, self._handle_setpoint_status)

    # -- commands --------------------------------------------------------------------------------
    def enable_hydraulics(self) -> float:
        """HYDRAULICS_CMD enable with the key; returns the send time (monotonic)."""
        return self._link.send_signals("HYDRAULICS_CMD", {"hydraulics_enable": 1, "hydraulics_key": HYDRAULICS_ENABLE_KEY})

    def disable_hydraulics(self) -> float:
        """HYDRAULICS_CMD disable (also clears the rig's latched fault before a re-enable)."""
        return self._link.send_signals("HYDRAULICS_CMD", {"hydraulics_enable": 0, "hydraulics_key": 0})

    def configure_sampling(self, sample_rate_hz: float, stream_enable: bool = True,
                           monitor_enable: bool = False) -> float:
        """SAMPLE_CONFIG: 1…5000 Hz, integer Hz on the wire; ``monitor_enable``: SAMPLE_MONITOR before
        each SAMPLE (2 frames per sample)."""
        _check_range("sample_rate_hz", sample_rate_hz, 1, 5000, "Hz")
        if sample_rate_hz != round(sample_rate_hz):
            raise ValueError(f"sample_rate_hz = {sample_rate_hz} Hz must be a whole number of Hz (wire resolution 1 Hz)")
        self._monitor_armed = False  # re-armed by the first monitor frame (frames in flight carry the old setting)
        self._monitor_missing = 0
        self.monitor_enabled = bool(monitor_enable and stream_enable)
        return self._link.send_signals("SAMPLE_CONFIG", {"sample_rate_hz": int(sample_rate_hz),
                                                         "stream_enable": int(stream_enable),
                                                         "monitor_enable": int(monitor_enable)})

    def configure_setpoints(self, point_period_s: float, stream_timeout_s: float, reset: bool = True) -> float:
        """SETPOINT_CONFIG: point period 100…10000 µs (whole µs), stream timeout 1…1000 ms (whole ms);
        ``reset`` empties the rig's buffer (next counter 0)."""
        period_us, timeout_ms = point_period_s * 1e6, stream_timeout_s * 1e3  # compared in whole µs / ms
        if not (abs(period_us - round(period_us)) <= 1e-6 and abs(timeout_ms - round(timeout_ms)) <= 1e-6):
            raise ValueError(f"point_period_s = {point_period_s} s and stream_timeout_s = {stream_timeout_s} s must be "
                             f"whole µs and ms (wire resolution)")
        if not (100 <= round(period_us) <= 10_000 and 1 <= round(timeout_ms) <= 1000):
            raise ValueError(f"point_period_s = {point_period_s} s or stream_timeout_s = {stream_timeout_s} s is outside "
                             f"0.0001…0.01 s or 0.001…1.0 s")
        return self._link.send_signals("SETPOINT_CONFIG", {"point_period_us": round(period_us),
                                                           "stream_timeout_ms": round(timeout_ms),
                                                           "setpoint_reset": int(reset)})

    def setpoint_frame(self, counter: int, points_m: Sequence[float], end: bool = False) -> can.Message:
        """A SETPOINT_STREAM frame: counter 0…255, 1…3 points (m, ±0.32767 m, sent as 0.01 mm)."""
        _check_range("setpoint_counter", counter, 0, 255, "")
        if not 1 <= len(points_m) <= POINTS_PER_FRAME:
            raise ValueError(f"{len(points_m)} points in a SETPOINT_STREAM frame (limit 1…{POINTS_PER_FRAME})")
        signals = {"setpoint_counter": int(counter), "setpoint_end": int(end), "setpoint_points": len(points_m)}
        for i in range(POINTS_PER_FRAME):
            point = float(points_m[i]) if i < len(points_m) else 0.0
            _check_range(f"point_{i}_m", point, -0.32768, 0.32767, "m")
            signals[f"point_{i}_mm"] = round(point * 1e5) / 100
        return can.Message(arbitration_id=self._setpoint_stream.frame_id,
                           data=self._setpoint_stream.encode(signals, strict=True), is_extended_id=False)

    def send_setpoints(self, counter: int, points_m: Sequence[float], end: bool = False) -> float:
        """SETPOINT_STREAM (see ``setpoint_frame``); returns the send time."""
        return self._link.send_logged(self.setpoint_frame(counter, points_m, end))

    def start_stream(self) -> float:
        """WAVEFORM_CMD STREAM: play the buffered setpoints (after a ramp to the first one)."""
        return self._link.send_logged(self._mode_frames[MODE_STREAM])

    def configure_limits(self, stroke_limit_m: float, force_limit_n: float, velocity_limit_m_s: float,
                         temperature_limit_c: float) -> float:
        """LIMIT_CONFIG: the rig firmware's own limits (SI in, wire units out)."""
        _check_range("stroke_limit_m", stroke_limit_m, 0.0, 0.65535, "m")
        _check_range("force_limit_n", force_limit_n, 0.0, 65535.0, "N")
        _check_range("velocity_limit_m_s", velocity_limit_m_s, 0.0, 6.5535, "m/s")
        _check_range("temperature_limit_c", temperature_limit_c, 0.0, 6553.5, "°C")
        return self._link.send_signals("LIMIT_CONFIG", {
            "stroke_limit_mm": round(stroke_limit_m * 1e5) / 100,
            "force_limit_n": round(force_limit_n),
            "velocity_limit_mm_s": round(velocity_limit_m_s * 1e4) / 10,
            "temperature_limit_c": round(temperature_limit_c * 10) / 10,
        })

    def start_sine(self, amplitude_m: float, frequency_hz: float, offset_m: float = 0.0, cycles: int = 0) -> float:
        """WAVEFORM_CMD sine: amplitude 0…0.65535 m, frequency 0…65.535 Hz, offset ±0.32767 m,
        cycles 0…4095 (0 = continuous)."""
        _check_range("amplitude_m", amplitude_m, 0.0, 0.65535, "m")
        _check_range("frequency_hz", frequency_hz, 0.0, 65.535, "Hz")
        _check_range("offset_m", offset_m, -0.32768, 0.32767, "m")
        _check_range("cycles", cycles, 0, 4095, "cycles")
        if cycles != int(cycles):
            raise ValueError(f"cycles = {cycles} must be a whole number")
        return self._waveform_command(MODE_SINE, amplitude_m, frequency_hz, offset_m, int(cycles))

    def hold(self) -> float:
        """WAVEFORM_CMD hold: stay at the present position."""
        return self._link.send_logged(self._mode_frames[MODE_HOLD])

    def ramp_to_neutral(self) -> float:
        """WAVEFORM_CMD ramp to neutral (mid stroke)."""
        return self._link.send_logged(self._mode_frames[MODE_RAMP_TO_NEUTRAL])

    def stop(self) -> float:
        """WAVEFORM_CMD stop."""
        return self._link.send_logged(self._mode_frames[MODE_STOP])

    def estop(self, source: int = ESTOP_SOURCE_HOST) -> float:
        """ESTOP (highest priority id); the rig ramps to neutral and latches FAULT. Returns send time."""
        frame = self._estop_frames.get(source)
        if frame is None:
            return self._link.send_signals("ESTOP", {"estop_magic": ESTOP_MAGIC, "estop_source": source})
        return self._link.send_logged(frame)

    def _waveform_command(self, mode: int, amplitude_m: float = 0.0, frequency_hz: float = 0.0,
                          offset_m: float = 0.0, cycles: int = 0) -> float:
        return self._link.send_signals("WAVEFORM_CMD", {
            "waveform_mode": mode,
            "amplitude_mm": round(amplitude_m * 1e5) / 100,
            "frequency_hz": round(frequency_hz * 1e3) / 1000,
            "offset_mm": round(offset_m * 1e5) / 100,
            "cycles": cycles,
        })

    # -- feedback (reader thread) ----------------------------------------------------------------
    def _handle_monitor(self, message: can.Message, host_time_s: float) -> None:
        try:
            self._monitor = self._monitor_decoder.decode(message.data)
        except struct.error:
            self._invalid(f"SAMPLE_MONITOR frame with {len(message.data)} data bytes (expected 8)")
            return
        if self.monitor_enabled:
            self._monitor_armed = True

    def _handle_sample(self, message: can.Message, host_time_s: float) -> None:
        try:
            counter, displacement_m, velocity_m_s, force_n = self._sample_decoder.decode(message.data)
        except struct.error:
            self._invalid(f"SAMPLE frame with {len(message.data)} data bytes (expected 8)")
            return
        monitor = self._monitor
        if monitor is not None and monitor[0] == counter:
            _, voltage_v, current_a, setpoint_m = monitor
            self._monitor_missing = 0
        else:
            voltage_v = current_a = setpoint_m = NAN
            if self._monitor_armed:
                self._monitor_missing += 1
                self.monitor_gaps += 1
                if self.on_monitor_gap is not None:
                    self.on_monitor_gap(counter, self._monitor_missing)
        handler = self.on_sample
        if handler is not None:
            handler(counter, host_time_s, displacement_m, velocity_m_s, force_n, voltage_v, current_a, setpoint_m)

    def _handle_setpoint_status(self, message: can.Message, host_time_s: float) -> None:
        try:
            raw = self._setpoint_status_message.decode(message.data, decode_choices=False)
        except Exception as exc:  # noqa: BLE001 - cantools raises several types on bad data
            self._invalid(f"SETPOINT_STATUS frame {bytes(message.data).hex()} undecodable: {exc}")
            return
        status = SetpointStatusFrame(state=label_of(SetpointState, raw["setpoint_state"], "STATE_{value}"),
                                     buffer_free=int(raw["setpoint_buffer_free"]),
                                     points_played=int(raw["setpoint_points_played"]),
                                     last_counter=int(raw["setpoint_last_counter"]), host_time_s=host_time_s)
        self.latest_setpoint_status = status
        if self.on_setpoint_status is not None:
            self.on_setpoint_status(status)

    def _handle_status(self, message: can.Message, host_time_s: float) -> None:
        try:
            raw = self._status_message.decode(message.data, decode_choices=False)
        except Exception as exc:  # noqa: BLE001 - cantools raises several types on bad data
            self._invalid(f"RIG_STATUS frame {bytes(message.data).hex()} undecodable: {exc}")
            return
        status = StatusFrame(
            state=label_of(RigState, raw["rig_state"], "STATE_{value}"),
            cycles_done=int(raw["cycles_done"]),
            fault_bits=int(raw["fault_bits"]),
            supply_pressure_pa=float(raw["supply_pressure_bar"]) * WIRE_UNIT_TO_SI["bar"],
            damper_temperature_c=float(raw["damper_temperature_c"]),
            host_time_s=host_time_s,
        )
        self.latest_status = status
        if self.on_status is not None:
            self.on_status(status)

    def _handle_fault(self, message: can.Message, host_time_s: float) -> None:
        try:
            raw = self._fault_message.decode(message.data, decode_choices=False)
        except Exception as exc:  # noqa: BLE001
            self._invalid(f"FAULT frame {bytes(message.data).hex()} undecodable: {exc}")
            return
        code = int(raw["fault_code"])
        frame = RigFaultFrame(code=code, name=label_of(RigFaultCode, code, "UNKNOWN_RIG_FAULT") if code else "UNKNOWN_RIG_FAULT",
                              action=label_of(FaultAction, raw["fault_action"], "{value}"),
                              fault_bits=int(raw["fault_bits"]), value=float(raw["fault_value"]),
                              host_time_s=host_time_s)
        if self.on_rig_fault is not None:
            self.on_rig_fault(frame)

    def _invalid(self, reason: str) -> None:
        if self.on_invalid_frame is not None:
            self.on_invalid_frame(reason)
