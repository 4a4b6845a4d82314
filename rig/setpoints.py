"""SetpointPlayer: the ``Rig``'s ``play_setpoints`` / ``setpoint_progress`` / ``stop_setpoints``.

``check_setpoints`` refuses (ValueError naming the limit) a reference the rig must not play: fewer
than 2 points, a non-finite point, a point beyond ``stroke_limit_m``, a step beyond
``velocity_limit_m_s`` · period, a period outside 100 µs…10 ms or not whole µs. A valid one is
streamed by a ``SetpointStreamer`` (one at a time; a new play stops the previous streamer); its
death is host fault SETPOINT_STREAM_DEAD (the interlocks' trip: safe state).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
from pzdrig.rig.config import RigLimits
from pzdrig.rig.drivers.actuator import HydraulicActuator, SetpointStatusFrame
from pzdrig.rig.drivers.setpoint_streamer import SetpointStreamer
from pzdrig.rig.interlocks import Interlocks
from pzdrig.rig.protocol.enums import SetpointState
from pzdrig.rig.records import FaultCode, SetpointProgress

POINT_PERIOD_MIN_S, POINT_PERIOD_MAX_S = 100e-6, 10e-3
"""SETPOINT_CONFIG.point_period_us range."""


def stream_timeout_for(point_period_s: float) -> float:
    """The rig's stream timeout for a point period, s: 10 frames' worth of points, at least 0.25 s,
    at most 1 s (the streamer sends a frame at every SETPOINT_STATUS, 20 ms, that frees 3 points)."""
    return round(min(max(0.25, 30 * point_period_s), 1.0), 3)


def check_setpoints(limits: RigLimits, displacement_m: np.ndarray, point_period_s: float) -> np.ndarray:
    """The reference as a float array, or ValueError naming the limit it breaks."""
    points = np.asarray(displacement_m, dtype=float).ravel()
    if len(points) < 2:
        raise ValueError(f"displacement_m has {len(points)} point(s) (limit: at least 2)")
    period_us = point_period_s * 1e6  # (100 * 1e-6 is 9.999999999999999e-05: compare whole µs)
    if not math.isfinite(period_us) or abs(period_us - round(period_us)) > 1e-6 or \
            not POINT_PERIOD_MIN_S * 1e6 <= round(period_us) <= POINT_PERIOD_MAX_S * 1e6:
        raise ValueError(f"point_period_s = {point_period_s} s is outside {POINT_PERIOD_MIN_S}…{POINT_PERIOD_MAX_S} s "
                         f"or not a whole number of µs (SETPOINT_CONFIG.point_period_us)")
    if not np.all(np.isfinite(points)):
        raise ValueError(f"displacement_m point {int(np.argmin(np.isfinite(points)))} is not finite")
    peak = int(np.argmax(np.abs(points)))
    if abs(points[peak]) > limits.stroke_limit_m:
        raise ValueError(f"displacement_m point {peak} = {points[peak] * 1e3:.2f} mm exceeds stroke_limit_m = "
                         f"±{limits.stroke_limit_m * 1e3:.2f} mm")
    steps = np.abs(np.diff(points)) / point_period_s
    fastest = int(np.argmax(steps))
    if steps[fastest] > limits.velocity_limit_m_s:
        raise ValueError(f"displacement_m step {fastest}→{fastest + 1} = {steps[fastest]:.4f} m/s "
                         f"exceeds velocity_limit_m_s = {limits.velocity_limit_m_s:.4f} m/s")
    return points


class SetpointPlayer:
    """Owns the current ``SetpointStreamer``; see the module docstring."""

    def __init__(self, actuator: HydraulicActuator, interlocks: Interlocks, limits: Callable[[], RigLimits]) -> None:
        self.actuator = actuator
        self.interlocks = interlocks
        self.limits = limits
        self.streamer: SetpointStreamer | None = None
        self._started_at = math.inf
        actuator.on_setpoint_status = self._on_status

    def play(self, displacement_m: np.ndarray, point_period_s: float) -> None:
        """Check, then stream ``displacement_m`` from a new streamer thread; returns at once."""
        points = check_setpoints(self.limits(), displacement_m, point_period_s)
        self.stop()
        streamer = SetpointStreamer(self.actuator, points, point_period_s, stream_timeout_for(point_period_s),
                                    self._on_dead)
        self._started_at = time.monotonic()
        self.streamer = streamer
        streamer.start()

    def stop(self) -> None:
        """Stop the streamer thread (no end frame; the owner sends HOLD). Never raises."""
        streamer = self.streamer
        if streamer is not None:
            streamer.stop()

    def stop_soon(self) -> None:
        """Tell the streamer to stop without waiting for its thread (for the trip reaction)."""
        streamer = self.streamer
        if streamer is not None:
            streamer.stop(timeout_s=0.0)

    def check(self) -> None:
        """Watchdog for the supervisor thread."""
        streamer = self.streamer
        if streamer is not None:
            streamer.check()

    def progress(self) -> SetpointProgress:
        streamer = self.streamer
        if streamer is None:
            return SetpointProgress(SetpointState.IDLE.name, 0, 0, 0, math.nan)
        status = self.actuator.latest_setpoint_status
        fresh = streamer.reset_confirmed and status is not None and status.host_time_s > self._started_at
        return SetpointProgress(state=status.state if fresh else SetpointState.IDLE.name,
                                points_total=streamer.points_total, points_sent=streamer.points_sent,
                                points_played=status.points_played if fresh else 0,
                                point_period_s=streamer.point_period_s)

    def _on_status(self, status: SetpointStatusFrame) -> None:
        streamer = self.streamer
        if streamer is not None:
            streamer.on_status(status)

    def _on_dead(self, reason: str) -> None:
        self.interlocks.report(FaultCode.SETPOINT_STREAM_DEAD, reason)
