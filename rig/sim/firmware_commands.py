"""The simulated firmware's command handlers (``FirmwareCommands``): every host frame of
rig/protocol/pzdrig.dbc (HEARTBEAT, ESTOP, HYDRAULICS_CMD, WAVEFORM_CMD, SAMPLE_CONFIG, LIMIT_CONFIG;
SETPOINT_CONFIG and SETPOINT_STREAM are the setpoint layer's) decoded and checked; a malformed or
out-of-limit command trips COMMAND_INVALID (no action).

Built on ``rig.sim.firmware_setpoints.FirmwareSetpoints``.
"""

from __future__ import annotations

import logging
import math

import can
from pzdrig.rig.protocol.dbc import ESTOP_MAGIC, HYDRAULICS_ENABLE_KEY
from pzdrig.rig.sim.firmware_params import (
    ACTION_NONE,
    ACTION_RAMP,
    COMMAND_INVALID,
    DISABLED,
    ENABLED_HOLD,
    ESTOP,
    FAULT,
    MODE_HOLD,
    MODE_RAMP_TO_NEUTRAL,
    MODE_SINE,
    MODE_STOP,
    MODE_STREAM,
    RAMPING,
    RUNNING,
    FirmwareLimits,
)
from pzdrig.rig.sim.firmware_setpoints import FirmwareSetpoints

log = logging.getLogger("pzdrig.rig.sim.firmware")  # the firmware's one logger, whichever layer logs


class FirmwareCommands(FirmwareSetpoints):
    """Decodes host frames and runs ``_on_<message name>`` for each."""

    def _handle(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        try:
            message = self.db.get_message_by_frame_id(msg.arbitration_id)
        except KeyError:
            return
        if message.senders != ["PZDRIG"]:
            return  # our own kind of frame from another node
        try:
            sig = message.decode(bytes(msg.data), decode_choices=False)
        except Exception as exc:  # noqa: BLE001 - cantools raises several types on a malformed payload; all trip COMMAND_INVALID
            log.warning("sim rig: bad %s frame: %s", message.name, exc)
            self.trip(COMMAND_INVALID, ACTION_NONE, msg.arbitration_id)
            return
        handler = getattr(self, f"_on_{message.name.lower()}")
        handler(sig)

    def _on_heartbeat(self, sig: dict) -> None:
        self._last_heartbeat = self.now()

    def _on_estop(self, sig: dict) -> None:
        if int(sig["estop_magic"]) != ESTOP_MAGIC:
            self.trip(COMMAND_INVALID, ACTION_NONE, sig["estop_magic"])
            return
        self.trip(ESTOP, ACTION_RAMP, sig["estop_source"])

    def _on_hydraulics_cmd(self, sig: dict) -> None:
        enable = int(sig["hydraulics_enable"]) == 1
        if not enable:
            self.state = DISABLED
            with self.plant.lock:
                self.plant.set_enabled(False)
            return
        if int(sig["hydraulics_key"]) != HYDRAULICS_ENABLE_KEY:
            self.trip(COMMAND_INVALID, ACTION_NONE, sig["hydraulics_key"])
            return
        if self.state != DISABLED:
            return  # already enabled (a latched fault needs disable + enable)
        self.fault_bits = 0
        self.state = ENABLED_HOLD
        with self.plant.lock:
            self.plant.set_enabled(True)

    def _on_waveform_cmd(self, sig: dict) -> None:
        mode = int(sig["waveform_mode"])
        if self.state in (DISABLED, FAULT):
            self.trip(COMMAND_INVALID, ACTION_NONE, mode)
            return
        if mode in (MODE_STOP, MODE_HOLD):
            with self.plant.lock:
                self.plant.hold()
            self.state = ENABLED_HOLD
            return
        if mode == MODE_RAMP_TO_NEUTRAL:
            with self.plant.lock:
                self.plant.ramp_to(0.0, self.plant.params.actuator.neutral_ramp_velocity_m_s)
            self.state = RAMPING
            return
        if mode == MODE_STREAM:
            self._start_stream()
            return
        if mode != MODE_SINE:
            self.trip(COMMAND_INVALID, ACTION_NONE, mode)
            return
        amplitude = sig["amplitude_mm"] * 1e-3
        frequency = sig["frequency_hz"]
        offset = sig["offset_mm"] * 1e-3
        cycles = int(sig["cycles"])
        hw = self.plant.params.actuator
        stroke = min(self.limits.stroke_limit_m, hw.stroke_limit_m)
        v_peak = 2 * math.pi * frequency * amplitude
        if amplitude <= 0 or frequency <= 0:
            self.trip(COMMAND_INVALID, ACTION_NONE, amplitude * 1e3 if amplitude <= 0 else frequency)
        elif abs(offset) + amplitude > stroke:
            self.trip(COMMAND_INVALID, ACTION_NONE, (abs(offset) + amplitude) * 1e3)
        elif v_peak > min(self.limits.velocity_limit_m_s, hw.velocity_limit_m_s):
            self.trip(COMMAND_INVALID, ACTION_NONE, v_peak * 1e3)
        else:
            with self.plant.lock:
                self.plant.start_sine(amplitude, frequency, offset, cycles, hw.neutral_ramp_velocity_m_s)
            self.state = RUNNING

    def _on_sample_config(self, sig: dict) -> None:
        rate = float(sig["sample_rate_hz"])
        if not 1.0 <= rate <= self.params.max_sample_rate_hz:
            self.trip(COMMAND_INVALID, ACTION_NONE, rate)
            return
        self.stream_enabled = int(sig["stream_enable"]) == 1
        self.monitor_enabled = int(sig["monitor_enable"]) == 1
        if rate != self.sample_rate_hz:
            self.sample_rate_hz = rate
            with self.plant.lock:
                self.plant.set_sampling(rate)

    def _on_limit_config(self, sig: dict) -> None:
        values = {
            "stroke_limit_m": sig["stroke_limit_mm"] * 1e-3,
            "force_limit_n": float(sig["force_limit_n"]),
            "velocity_limit_m_s": sig["velocity_limit_mm_s"] * 1e-3,
            "temperature_limit_c": float(sig["temperature_limit_c"]),
        }
        bad = [v for v in values.values() if v <= 0]
        if bad:
            self.trip(COMMAND_INVALID, ACTION_NONE, bad[0])
            return
        self.limits = FirmwareLimits(**values)
