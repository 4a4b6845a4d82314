"""The simulated firmware's supervision (``FirmwareSupervision``): rig state and latched faults (``trip``:
FAULT frame, hold or ramp to neutral), the heartbeat watchdog, the run-time limits, and RIG_STATUS.

Rules: rig/protocol/README.md. Built on ``rig.sim.firmware_stream.FirmwareStream``.
"""

from __future__ import annotations

import time

import can
import numpy as np
from pzdrig.rig.sim.faults import FaultInjector
from pzdrig.rig.sim.firmware_params import (
    ACTION_HOLD,
    ACTION_NONE,
    ACTION_RAMP,
    COMMAND_INVALID,
    DISABLED,
    ESTOP,
    FAULT,
    FORCE_LIMIT,
    HEARTBEAT_LOST,
    SERVO_ERROR,
    STROKE_LIMIT,
    SUPPLY_PRESSURE_LOST,
    TEMPERATURE_LIMIT,
    VELOCITY_LIMIT,
    FirmwareLimits,
    FirmwareParams,
)
from pzdrig.rig.sim.firmware_stream import FirmwareStream
from pzdrig.rig.sim.plant import Plant
from pzdrig.rig.sim.sensors import SensorModel


class FirmwareSupervision(FirmwareStream):
    """Rig state, fault latching and the watchdog and limit checks of the simulated firmware."""

    def __init__(
        self,
        bus: can.BusABC,
        plant: Plant,
        sensors: SensorModel,
        faults: FaultInjector,
        params: FirmwareParams | None = None,
        seed: int | None = None,
    ) -> None:
        super().__init__(bus, plant, sensors, faults, params, seed)
        self.limits = FirmwareLimits()
        self.state = DISABLED
        self.fault_bits = 0
        self._last_heartbeat: float | None = None
        self._next_status = 0.0
        self.fault_log: list[tuple[float, int, int, float]] = []  # (time_s, code, action, value)

    def trip(self, code: int, action: int, value: float) -> None:
        """Latch fault ``code`` (FAULT frame once per new fault) and take ``action``."""
        bit = 1 << code
        if code != COMMAND_INVALID and self.fault_bits & bit:
            return
        if code != COMMAND_INVALID:
            self.fault_bits |= bit
        self.fault_log.append((time.time(), code, action, value))
        self._send_signals(
            "FAULT",
            {
                "fault_code": code,
                "fault_action": action,
                "fault_bits": self.fault_bits | bit,
                "fault_value": float(np.clip(value, -2147483.648, 2147483.647)),
            },
        )
        if action == ACTION_NONE:
            return
        escalate = self.state != FAULT or code == ESTOP
        if self.state != DISABLED:
            self.state = FAULT
        if not escalate:
            return
        with self.plant.lock:
            if action == ACTION_HOLD:
                self.plant.hold()
            elif action == ACTION_RAMP:
                v = (
                    self.params.estop_ramp_velocity_m_s
                    if code == ESTOP
                    else self.plant.params.actuator.neutral_ramp_velocity_m_s
                )
                self.plant.ramp_to(0.0, v)

    def _check_watchdog(self, now: float) -> None:
        if self._last_heartbeat is None:
            return  # armed by the first heartbeat
        silence = now - self._last_heartbeat
        if silence > self.params.heartbeat_timeout_s:
            self._last_heartbeat = None
            self.trip(HEARTBEAT_LOST, ACTION_RAMP, silence * 1e3)  # value in ms

    def _check_runtime(self, truth: dict, now: float) -> None:
        if self.state == DISABLED or not hasattr(self, "_measured_peak"):
            return
        peak = self._measured_peak
        lim = self.limits
        if peak["displacement"] > lim.stroke_limit_m:
            self.trip(STROKE_LIMIT, ACTION_HOLD, peak["displacement"] * 1e3)
        if peak["force"] > lim.force_limit_n:
            self.trip(FORCE_LIMIT, ACTION_HOLD, peak["force"])
        if peak["velocity"] > lim.velocity_limit_m_s:
            self.trip(VELOCITY_LIMIT, ACTION_HOLD, peak["velocity"] * 1e3)
        if self._temperature_last > lim.temperature_limit_c:
            self.trip(TEMPERATURE_LIMIT, ACTION_RAMP, self._temperature_last)
        if truth["supply_pressure_pa"] < self.params.supply_pressure_min_pa:
            self.trip(SUPPLY_PRESSURE_LOST, ACTION_HOLD, truth["supply_pressure_pa"] / 1e5)
        elif abs(truth["reference_m"] - truth["displacement_m"]) > self.params.servo_error_limit_m:
            self.trip(SERVO_ERROR, ACTION_HOLD, (truth["reference_m"] - truth["displacement_m"]) * 1e3)

    def _send_status(self, truth: dict) -> None:
        if (stall := self.faults.get("stall_feedback")) and stall["status"]:
            return
        self._send_signals(
            "RIG_STATUS",
            {
                "rig_state": self.state,
                "cycles_done": truth["cycles_done"] % 4096,
                "fault_bits": self.fault_bits,
                "supply_pressure_bar": min(max(truth["supply_pressure_pa"], 0.0) / 1e5, 6553.5),
                "damper_temperature_c": self.sensors.temperature(truth["damper_temperature_c"]),
            },
        )
