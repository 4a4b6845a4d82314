"""The simulated firmware's setpoint stream (``FirmwareSetpoints``): SETPOINT_CONFIG, SETPOINT_STREAM into
the plant's setpoint ring, WAVEFORM_CMD STREAM, the stream's supervision and SETPOINT_STATUS.

Rules (rig/protocol/README.md, "Setpoint stream"):
- SETPOINT_CONFIG: point period 100…10000 µs, stream timeout 1…1000 ms (else COMMAND_INVALID);
  ``setpoint_reset`` empties the ring (playing stops: hold), state IDLE, next counter 0.
- SETPOINT_STREAM in IDLE/FILLING/PLAYING: its counter must be the last + 1 (mod 256), else
  SETPOINT_GAP (HOLD, state FAULT). A frame with 0 points, a point beyond the stroke limit, a step
  beyond the velocity limit (+ one 0.01 mm quantum), more points than free, or a frame after the end frame is COMMAND_INVALID
  (the stream is lost: setpoint state FAULT, and HOLD + rig FAULT if it was playing). Frames in DONE
  or FAULT (late frames of a stopped stream) are ignored.
- WAVEFORM_CMD STREAM: needs FILLING with >= 2 points (else COMMAND_INVALID); rig RUNNING.
- While playing: ring dry before the end frame, or no SETPOINT_STREAM for ``stream_timeout_ms``
  before the end frame -> SETPOINT_TIMEOUT (HOLD, FAULT). At the end frame's last point the
  reference holds there: setpoint DONE, rig ENABLED_HOLD. Any other waveform command, a trip or a
  hydraulics disable ends playing (DONE after a command, FAULT after a trip or disable).

Built on ``rig.sim.firmware_supervision.FirmwareSupervision``; ``FirmwareCommands`` builds on it.
"""

from __future__ import annotations

import can
from pzdrig.rig.sim.actuator import AC_MODE, AC_SP_PERIOD, AC_SP_WRITTEN, SP_FLAG_DONE, SP_FLAG_DRY
from pzdrig.rig.sim.actuator import MODE_STREAM as PLANT_MODE_STREAM
from pzdrig.rig.sim.faults import FaultInjector
from pzdrig.rig.sim.firmware_params import (
    ACTION_HOLD,
    ACTION_NONE,
    COMMAND_INVALID,
    ENABLED_HOLD,
    RUNNING,
    SETPOINT_GAP,
    SETPOINT_TIMEOUT,
    SP_DONE,
    SP_FAULT,
    SP_FILLING,
    SP_IDLE,
    SP_PLAYING,
    FirmwareParams,
)
from pzdrig.rig.sim.firmware_supervision import FirmwareSupervision
from pzdrig.rig.sim.plant import Plant
from pzdrig.rig.sim.sensors import SensorModel

NO_COUNTER = 255
"""``setpoint_last_counter`` after a reset (the next frame's counter is 0)."""


class FirmwareSetpoints(FirmwareSupervision):
    """Setpoint ring, stream checks and SETPOINT_STATUS of the simulated firmware."""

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
        self.setpoint_state = SP_IDLE
        self.point_period_s = 1e-3
        self.stream_timeout_s = 0.1
        self._last_counter = NO_COUNTER
        self._end_received = False
        self._last_stream_frame = 0.0
        self._next_setpoint_status = 0.0
        self.setpoint_frames = 0
        with self.plant.lock:
            self.plant.reset_setpoints(self.point_period_s, self.params.setpoint_buffer_points)

    # -- frames ----------------------------------------------------------------------------------
    def _on_setpoint_config(self, sig: dict) -> None:
        period_us = float(sig["point_period_us"])
        timeout_ms = float(sig["stream_timeout_ms"])
        if not 100 <= period_us <= 10_000:
            self.trip(COMMAND_INVALID, ACTION_NONE, period_us)
            return
        if not 1 <= timeout_ms <= 1000:
            self.trip(COMMAND_INVALID, ACTION_NONE, timeout_ms)
            return
        self.point_period_s = period_us * 1e-6
        self.stream_timeout_s = timeout_ms * 1e-3
        if int(sig["setpoint_reset"]) == 1:
            with self.plant.lock:
                self.plant.reset_setpoints(self.point_period_s)  # playing stops: hold where the reference is
            self._last_counter = NO_COUNTER
            self._end_received = False
            self.setpoint_state = SP_IDLE
            if self.state == RUNNING:
                self.state = ENABLED_HOLD
        else:
            with self.plant.lock:
                self.plant.acmd[AC_SP_PERIOD] = self.point_period_s

    def _on_setpoint_stream(self, sig: dict) -> None:
        if self.setpoint_state in (SP_DONE, SP_FAULT):
            return  # late frames of a stopped or failed stream
        counter = int(sig["setpoint_counter"])
        expected = (self._last_counter + 1) % 256
        if counter != expected:
            self._stream_failed(SETPOINT_GAP, float((counter - expected) % 256))  # frames missing
            return
        n = int(sig["setpoint_points"])
        points = [sig[f"point_{i}_mm"] * 1e-3 for i in range(min(n, 3))]
        bad = self._invalid_points(points) if not self._end_received else float(counter)
        if n < 1 or bad is not None:
            self._stream_failed(COMMAND_INVALID, float(n) if n < 1 else bad)
            return
        with self.plant.lock:
            self.plant.append_setpoints(points, end=int(sig["setpoint_end"]) == 1)
        self._last_counter = counter
        self._end_received = int(sig["setpoint_end"]) == 1
        self._last_stream_frame = self.now()
        self.setpoint_frames += 1
        if self.setpoint_state == SP_IDLE:
            self.setpoint_state = SP_FILLING

    def _invalid_points(self, points: list[float]) -> float | None:
        """The first offending value (mm, or mm/s for a step) of a frame's points, None if all are valid."""
        hw = self.plant.params.actuator
        stroke = min(self.limits.stroke_limit_m, hw.stroke_limit_m)
        velocity = min(self.limits.velocity_limit_m_s, hw.velocity_limit_m_s)
        with self.plant.lock:
            written = int(self.plant.acmd[AC_SP_WRITTEN])
            previous = float(self.plant.spbuf[(written - 1) % self.plant.spbuf.shape[0]]) if written else None
            free = self.plant.setpoint_free()
        if len(points) > free:
            return float(len(points) - free)
        for point in points:
            if abs(point) > stroke:
                return point * 1e3
            # one wire quantum (0.01 mm) of slack: rounding both ends of a step at the limit may add it
            if previous is not None and (abs(point - previous) - 1e-5) / self.point_period_s > velocity:
                return (point - previous) / self.point_period_s * 1e3
            previous = point
        return None

    def _stream_failed(self, code: int, value: float) -> None:
        playing = self.setpoint_state == SP_PLAYING
        self.setpoint_state = SP_FAULT
        self.trip(code, ACTION_HOLD if playing or code != COMMAND_INVALID else ACTION_NONE, value)

    def _start_stream(self) -> None:
        """WAVEFORM_CMD STREAM (the caller checked the rig state)."""
        with self.plant.lock:
            written = int(self.plant.acmd[AC_SP_WRITTEN])
        if self.setpoint_state != SP_FILLING or written < 2:
            self.trip(COMMAND_INVALID, ACTION_NONE, float(written))
            return
        with self.plant.lock:
            self.plant.start_stream(self.plant.params.actuator.neutral_ramp_velocity_m_s)
        self.setpoint_state = SP_PLAYING
        self._last_stream_frame = max(self._last_stream_frame, self.now())
        self.state = RUNNING

    # -- supervision (every cycle) ---------------------------------------------------------------
    def _check_setpoints(self, now: float) -> None:
        if self.setpoint_state != SP_PLAYING:
            return
        with self.plant.lock:
            mode = int(self.plant.acmd[AC_MODE])
            _, flag = self.plant.setpoint_progress()
        silence = now - self._last_stream_frame
        if flag == SP_FLAG_DONE:
            self.setpoint_state = SP_DONE
        elif flag == SP_FLAG_DRY:
            self.setpoint_state = SP_FAULT
            self.trip(SETPOINT_TIMEOUT, ACTION_HOLD, silence * 1e3)  # ms since the last stream frame
        elif mode != PLANT_MODE_STREAM or self.state != RUNNING:
            self.setpoint_state = SP_DONE if self.state == ENABLED_HOLD else SP_FAULT
            if mode == PLANT_MODE_STREAM:
                with self.plant.lock:
                    self.plant.hold()
        elif not self._end_received and silence > self.stream_timeout_s:
            self.setpoint_state = SP_FAULT
            self.trip(SETPOINT_TIMEOUT, ACTION_HOLD, silence * 1e3)

    def _maybe_send_setpoint_status(self, now: float) -> None:
        if now < self._next_setpoint_status:
            return
        self._next_setpoint_status = max(self._next_setpoint_status + self.params.setpoint_status_period_s, now)
        if (stall := self.faults.get("stall_feedback")) and stall["status"]:
            return
        with self.plant.lock:
            played, _ = self.plant.setpoint_progress()
            free = self.plant.setpoint_free()
        if self.setpoint_state in (SP_IDLE, SP_FILLING):
            played = 0
        self._send_signals("SETPOINT_STATUS", {
            "setpoint_state": self.setpoint_state,
            "setpoint_last_counter": self._last_counter,
            "setpoint_buffer_free": min(max(free, 0), 65535),
            "setpoint_points_played": played % (1 << 32),
        })
