"""The ``Rig`` facade: one object that connects to a rig (real or simulated) and keeps it safe.

Threads: the CAN reader (decode + interlock checks + sample listeners), the CAN frame listeners
(both ``CanLink``), the heartbeat (``rig.drivers.heartbeat``: a child process of its own on buses
that allow it, else a thread), the ``Supervisor`` (staleness checks and heartbeat feed every 5 ms)
and the ``AmplifierWorker`` (zeroing on a trip, status poll, the ``VoltageCache``); while a reference
is played, the ``SetpointStreamer`` (``rig.setpoints``) keeps the rig's setpoint buffer filled.
A trip sends the actuator command at once from the thread that detected it and hands the
amplifier's 0 V to the worker, so the reader is never blocked on serial I/O.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import can
import numpy as np
from pzdrig.rig.amplifier_worker import AmplifierWorker
from pzdrig.rig.config import RigConfig, RigLimits
from pzdrig.rig.drivers.actuator import ESTOP_SOURCE_HOST, HydraulicActuator, RigFaultFrame, StatusFrame
from pzdrig.rig.drivers.amplifier import PiezoAmplifier
from pzdrig.rig.drivers.heartbeat import HOST_FAULT, HOST_IDLE, HOST_RUNNING, heartbeat_for
from pzdrig.rig.errors import RigError, RigFaulted
from pzdrig.rig.interlocks import Interlocks, Reaction
from pzdrig.rig.link.can_link import CanLink
from pzdrig.rig.link.errors import LinkError
from pzdrig.rig.link.serial_link import SerialLink
from pzdrig.rig.link_health import link_health
from pzdrig.rig.monitor_watch import MonitorWatch
from pzdrig.rig.protocol.amplifier_lines import AmplifierCommandError
from pzdrig.rig.protocol.dbc import dbc_sha256
from pzdrig.rig.protocol.enums import RigState
from pzdrig.rig.records import UNKNOWN_RIG_STATE, Fault, FaultCode, RigStatus, Sample, SetpointProgress
from pzdrig.rig.setpoints import SetpointPlayer
from pzdrig.rig.sine_limits import check_sine
from pzdrig.rig.supervisor import Supervisor
from pzdrig.rig.trip import TripReaction
from pzdrig.rig.voltage_cache import VoltageCache

__all__ = ["Rig", "RigError", "RigFaulted", "Sample", "Fault", "RigStatus", "SetpointProgress"]


class Rig:
    """Rig controller (CAN) + piezo amplifier (serial) behind interlocks. SI units throughout."""

    def __init__(self, config: RigConfig) -> None:
        self.config = config
        self._limits = config.limits
        self._link = CanLink(config.can.bus_kwargs(), on_fault=self._on_link_fault)
        self._heartbeat = heartbeat_for(config, self._link, on_fault=self._on_link_fault)
        self._serial = SerialLink(config.amplifier_url, baudrate=config.amplifier_baudrate,
                                  timeout_s=config.amplifier_timeout_s, on_fault=self._on_link_fault)
        self.actuator = HydraulicActuator(self._link)
        self.amplifier = PiezoAmplifier(self._serial, self._limits.voltage_min_v, self._limits.voltage_max_v)
        self.interlocks = Interlocks(self._limits, config.sample_rate_hz, lambda *trip: self._reaction(*trip))
        self._check_sample = self.interlocks.check_sample
        self.actuator.on_sample = self._on_sample
        self.actuator.on_status = self._on_status
        self.actuator.on_rig_fault = self._on_rig_fault
        self.actuator.on_invalid_frame = lambda reason: self.interlocks.report(FaultCode.FRAME_INVALID, reason)
        self._sample_listeners: list[Callable[[Sample], None]] = []
        self._connected = False
        self._closing = threading.Event()
        self._voltages = VoltageCache()
        self._amp_worker = AmplifierWorker(self.amplifier, self._serial, self.interlocks, lambda: self._limits,
                                           self._voltages, config.amplifier_poll_period_s, self._closing)
        self._reaction = TripReaction(self.actuator, self._heartbeat, self._amp_worker)
        self._supervisor = Supervisor(self.interlocks, self._link, self._heartbeat, self._closing)
        self.setpoints = SetpointPlayer(self.actuator, self.interlocks, lambda: self._limits)
        self._supervisor.watchdogs = [self.setpoints.check]
        self._reaction.stop_motion = self.setpoints.stop_soon
        self.monitor_watch = MonitorWatch(self.interlocks, lambda: self._reaction.fault_listeners)
        self.actuator.on_monitor_gap = self.monitor_watch
        self._sample_rate_hz = config.sample_rate_hz
        self._monitor = True
        self._amplifier_identity: dict[str, str] = {}
        self.last_sample: Sample | None = None
        self.safe_state_reason = ""
        self.trip_latencies_s = self._reaction.latencies_s
        """Sample arrival -> stop command sent, s, for every sample-triggered trip."""

    @classmethod
    def from_config(cls, config: RigConfig) -> Rig:
        return cls(config)

    # -- lifecycle -------------------------------------------------------------------------------
    def connect(self, status_timeout_s: float = 2.0) -> None:
        """Open both links, start the threads, send limits and sampling; amplifier to 0 V, output off.

        Raises RigError (links closed again) if the rig sends no RIG_STATUS within ``status_timeout_s``
        or the amplifier does not identify itself."""
        if self._connected:
            return
        self._closing.clear()
        self.actuator.latest_status = None  # wait for a fresh RIG_STATUS (also on a reconnect)
        try:
            self._link.open()
            self._heartbeat.host_state = HOST_IDLE
            self._heartbeat.start()
            deadline = time.monotonic() + status_timeout_s
            while self.actuator.latest_status is None:
                if time.monotonic() > deadline:
                    raise RigError(f"no RIG_STATUS from the rig controller on {self._link.channel_info} "
                                   f"within {status_timeout_s} s")
                time.sleep(0.005)
            self._serial.open()
            self._amplifier_identity = self.amplifier.identify()
            errors = self.amplifier.zero()
            if errors:
                raise RigError(f"amplifier on {self.config.amplifier_url} did not go to 0 V: {errors[0]}")
            self._send_limits()
        except (RigError, LinkError, AmplifierCommandError) as exc:
            self._heartbeat.stop()
            self._link.close()
            self._serial.close()
            raise RigError(str(exc)) from exc
        self._connected = True
        self.interlocks.expect_status(True)
        self.configure_sampling(self._sample_rate_hz, self._monitor)
        self._supervisor.start()
        self._amp_worker.start()

    def close(self) -> None:
        """safe_state(), then stop threads and close links (idempotent, never raises)."""
        if self._connected:
            self.safe_state("rig closed")
        self._connected = False
        self._closing.set()
        self.interlocks.expect_status(False)
        self.interlocks.expect_samples(None)
        self._heartbeat.stop()  # before the supervisor stops feeding it: an orderly stop, not a fault
        self._supervisor.join()
        self._amp_worker.join()
        self._link.close()
        self._serial.close()

    def __enter__(self) -> Rig:
        self.connect()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- listeners -------------------------------------------------------------------------------
    def add_sample_listener(self, cb: Callable[[Sample], None]) -> None:
        """``cb(sample)`` on the reader thread for every checked, non-duplicate SAMPLE; keep it short.
        An exception in ``cb`` is recorded as fault LISTENER_ERROR (and trips)."""
        self._sample_listeners = [*self._sample_listeners, cb]

    def remove_sample_listener(self, cb: Callable[[Sample], None]) -> None:
        self._sample_listeners = [item for item in self._sample_listeners if item is not cb]

    def add_fault_listener(self, cb: Callable[[Fault], None]) -> None:
        """``cb(fault)`` after the safe reaction was started, on the thread that detected it."""
        self._reaction.fault_listeners = [*self._reaction.fault_listeners, cb]

    def add_frame_listener(self, listener: can.Listener) -> None:
        """Raw CAN traffic (received and sent), e.g. ``can.Logger("run/can.blf")``."""
        self._link.add_frame_listener(listener)

    def remove_frame_listener(self, listener: can.Listener) -> None:
        self._link.remove_frame_listener(listener)

    def flush_frame_listeners(self, timeout_s: float = 1.0) -> bool:
        """Wait until the frame listeners got every frame queued so far; False on timeout."""
        return self._link.flush_frame_listeners(timeout_s)

    # -- commands --------------------------------------------------------------------------------
    def enable_hydraulics(self) -> None:
        self._require_no_faults("enable_hydraulics")
        self.actuator.enable_hydraulics()

    def disable_hydraulics(self) -> None:
        self.actuator.disable_hydraulics()
        self._heartbeat.host_state = HOST_FAULT if self.interlocks.tripped else HOST_IDLE

    def configure_sampling(self, sample_rate_hz: float, monitor: bool = True) -> None:
        """SAMPLE stream at 1…5000 Hz (whole Hz); ``monitor``: SAMPLE_MONITOR too (stack voltage and
        current, displacement setpoint in every Sample; 2 frames per sample). Restarts counter and
        staleness tracking."""
        self.actuator.configure_sampling(sample_rate_hz, stream_enable=True, monitor_enable=monitor)
        self._sample_rate_hz = sample_rate_hz
        self._monitor = monitor
        self.interlocks.expect_samples(sample_rate_hz)

    def set_voltage(self, voltage_v: float) -> None:
        """Stack voltage setpoint, validated against voltage_min_v…voltage_max_v (within −20…150 V);
        switches the output on for a non-zero setpoint."""
        self.amplifier.check_voltage(voltage_v)
        if voltage_v != 0.0:
            self._require_no_faults("set_voltage")
        self.amplifier.set_voltage(voltage_v)
        self._amp_worker.setpoint_v = voltage_v
        if voltage_v != 0.0:
            self.amplifier.output_on()

    def wait_voltage_settled(self, tolerance_v: float = 0.5, timeout_s: float = 5.0) -> float:
        """Wait until the measured voltage is within ``tolerance_v`` of the setpoint; returns it, V."""
        asked = time.monotonic()
        measured = self.amplifier.wait_voltage_settled(self._amp_worker.setpoint_v, tolerance_v, timeout_s)
        return self._voltages.remember(measured, asked)

    def measured_voltage_v(self) -> float:
        """Ask the amplifier now (one serial round trip), V. For tagging and displays use the cached
        ``last_measured_voltage_v``, which the amplifier worker refreshes every poll period."""
        asked = time.monotonic()
        return self._voltages.remember(self.amplifier.measured_voltage_v(), asked)

    @property
    def last_measured_voltage_v(self) -> float:
        """Latest measured stack voltage (amplifier worker poll, ``amplifier_poll_period_s``, or the
        last explicit query), V; NaN before the first measurement. No serial I/O."""
        return self._voltages.voltage_v

    @property
    def last_measured_voltage_age_s(self) -> float:
        """Age of ``last_measured_voltage_v``, s (inf before the first measurement)."""
        return self._voltages.age_s

    @property
    def heartbeat_max_interval_s(self) -> float:
        """Longest time between two heartbeat sends since connect, s (the rig trips at 0.1 s)."""
        return self._heartbeat.max_interval_s

    @property
    def reader_cpu_time_s(self) -> float:
        """CPU time used so far by the CAN frame reader thread, s (for the acquisition benchmark)."""
        return self._link.reader_cpu_time_s

    def link_health(self) -> dict[str, Any]:
        """JSON-able CAN link diagnostics (``rig.link_health``): threads, heartbeat, frames, monitor gaps."""
        return link_health(self._link, self._heartbeat, self.actuator, self.setpoints)

    def start_sine(self, amplitude_m: float, frequency_hz: float, offset_m: float = 0.0, cycles: int = 0) -> None:
        """Sine about ``offset_m``; refused (ValueError naming the limit) if the peak stroke or peak
        velocity 2·π·f·A would exceed the limits, or (RigFaulted) while faults are latched."""
        check_sine(self._limits, amplitude_m, frequency_hz, offset_m)
        self._require_no_faults("start_sine")
        self.actuator.start_sine(amplitude_m, frequency_hz, offset_m, cycles)
        self._heartbeat.host_state = HOST_RUNNING

    def play_setpoints(self, displacement_m: np.ndarray, point_period_s: float) -> None:
        """Stream a displacement reference (m, one point per ``point_period_s``, >= 2 points) and play it;
        returns at once. ValueError naming the limit (stroke, step velocity, period); RigFaulted while
        faults are latched. The rig first ramps to point 0, and holds at the last point at the end."""
        self._require_no_faults("play_setpoints")
        self.setpoints.play(displacement_m, point_period_s)
        self._heartbeat.host_state = HOST_RUNNING

    def setpoint_progress(self) -> SetpointProgress:
        return self.setpoints.progress()

    def stop_setpoints(self) -> None:
        """Stop streaming and hold."""
        self.setpoints.stop()
        self.hold()

    def hold(self) -> None:
        self.actuator.hold()
        self._heartbeat.host_state = HOST_FAULT if self.interlocks.tripped else HOST_IDLE

    def ramp_to_neutral(self) -> None:
        self.actuator.ramp_to_neutral()
        self._heartbeat.host_state = HOST_FAULT if self.interlocks.tripped else HOST_IDLE

    def estop(self, reason: str) -> None:
        """ESTOP frame at once, then streamer stop, amplifier 0 V + output off; records fault ESTOP. Never raises."""
        with contextlib.suppress(Exception):  # the link records BUS_ERROR; go on to the amplifier
            self.actuator.estop(ESTOP_SOURCE_HOST)
        self.setpoints.stop()
        self._amp_worker.zero()
        with contextlib.suppress(Exception):  # recording the fault must not undo an e-stop already sent
            self.interlocks.report(FaultCode.ESTOP, f"estop requested: {reason}", reaction=Reaction.NONE)

    def safe_state(self, reason: str) -> None:
        """Actuator ramp to neutral + amplifier 0 V, output off. Never raises; tries both devices.
        (No waveform command while the rig reports FAULT/DISABLED: it has stopped by itself.) Stops the
        setpoint streamer first."""
        self.setpoints.stop()
        try:
            if not self._reaction.rig_already_stopped():
                self.actuator.ramp_to_neutral()
        except Exception:  # noqa: BLE001
            pass
        self._amp_worker.zero()
        self._heartbeat.host_state = HOST_FAULT if self.interlocks.tripped else HOST_IDLE
        self.safe_state_reason = reason

    def reset_faults(self, confirm_timeout_s: float = 1.0) -> None:
        """Clear latched faults on host, rig (hydraulics off: re-enable afterwards) and amplifier;
        restarts a dead reader/heartbeat and reopens a lost amplifier port. Waits for a RIG_STATUS
        confirming DISABLED, so rig faults reported before the reset are not re-latched after it."""
        if not self._link.reader_alive or not self._heartbeat.alive:
            self._supervisor.relink()
        self._amp_worker.reopen()
        disabled_at = self.actuator.disable_hydraulics()
        deadline = disabled_at + confirm_timeout_s
        while True:  # fault frames sent before the disable arrive before this status (bus order)
            status = self.actuator.latest_status
            if status is not None and status.host_time_s > disabled_at and status.state == RigState.DISABLED.name:
                break
            if time.monotonic() > deadline:
                raise RigError(f"reset_faults: the rig did not report DISABLED within {confirm_timeout_s} s "
                               f"(last state {status.state if status else 'none'})")
            time.sleep(0.002)
        self.amplifier.clear_faults()
        self.interlocks.reset(rig_fault_bits=status.fault_bits)
        self.monitor_watch.reset()
        self._heartbeat.host_state = HOST_IDLE

    # -- state -----------------------------------------------------------------------------------
    def status(self) -> RigStatus:
        frame = self.actuator.latest_status
        if frame is None:
            return RigStatus(UNKNOWN_RIG_STATE, 0, 0, math.nan, math.nan, math.inf)
        return RigStatus(frame.state, frame.cycles_done, frame.fault_bits, frame.supply_pressure_pa,
                         frame.damper_temperature_c, time.monotonic() - frame.host_time_s)

    @property
    def faults(self) -> list[Fault]:
        """Faults recorded since the last ``reset_faults()``."""
        return list(self.interlocks.faults)

    @property
    def limits(self) -> RigLimits:
        return self._limits

    def set_limits(self, limits: RigLimits) -> None:
        """Replace the host limits and send the rig firmware's LIMIT_CONFIG."""
        self.amplifier.set_voltage_limits(limits.voltage_min_v, limits.voltage_max_v)
        self._limits = limits
        self.interlocks.set_limits(limits)
        self.interlocks.set_sample_rate(self._sample_rate_hz)
        if self._connected:
            self._send_limits()

    @property
    def connected(self) -> bool:
        return self._connected

    def config_snapshot(self) -> dict[str, Any]:
        """JSON-able description for run metadata."""
        return {
            "config": self.config.model_dump(mode="json"),
            "limits": self._limits.model_dump(mode="json"),
            "sample_rate_hz": self._sample_rate_hz,
            "monitor": self._monitor,
            "dbc_sha256": dbc_sha256(),
            "can_channel_info": self._link.channel_info,
            "amplifier_identity": dict(self._amplifier_identity),
        }

    # -- internals -------------------------------------------------------------------------------
    def _send_limits(self) -> None:
        limits = self._limits
        self.actuator.configure_limits(limits.stroke_limit_m, limits.force_limit_n, limits.velocity_limit_m_s,
                                       limits.damper_temperature_limit_c)

    def _require_no_faults(self, action: str) -> None:
        if not self._connected:
            raise RigError(f"{action}: rig is not connected")
        faults = self.interlocks.faults
        if self.interlocks.tripped:
            raise RigFaulted(f"{action} refused: faults latched ({', '.join(f.code for f in faults)}); "
                             f"call reset_faults() first")

    def _on_sample(self, counter: int, host_time_s: float, displacement_m: float, velocity_m_s: float,
                   force_n: float, stack_voltage_v: float, stack_current_a: float, setpoint_m: float) -> None:
        if not self._check_sample(counter, host_time_s, displacement_m, velocity_m_s, force_n):
            return
        sample = Sample(counter, host_time_s, displacement_m, velocity_m_s, force_n, stack_voltage_v,
                        stack_current_a, setpoint_m)
        self.last_sample = sample
        for cb in self._sample_listeners:
            try:
                cb(sample)
            except Exception as exc:  # noqa: BLE001 - recorded and tripped, the reader goes on
                self.interlocks.report(FaultCode.LISTENER_ERROR, f"sample listener {cb!r} raised "
                                       f"{type(exc).__name__}: {exc}")

    def _on_status(self, status: StatusFrame) -> None:
        self.interlocks.check_status(status.state, status.fault_bits, status.supply_pressure_pa,
                                     status.damper_temperature_c, status.host_time_s)

    def _on_rig_fault(self, frame: RigFaultFrame) -> None:
        self.interlocks.on_rig_fault(frame.name, frame.action, frame.fault_bits, frame.value)

    def _on_link_fault(self, code: str, reason: str, value: float | None) -> None:
        self.interlocks.report(code, reason, value)
