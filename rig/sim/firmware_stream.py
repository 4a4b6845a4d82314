"""The simulated firmware's bus side (``FirmwareStream``): its clock, the receive and transmit path under
the injected bus faults (bus-off, dropped and duplicated frames), CAN error frames, and the SAMPLE
stream (sensor model, spikes and dropouts, 16-bit sample counter, fast frame encoding), with a
SAMPLE_MONITOR frame just before each SAMPLE while ``monitor_enabled`` (dropped and duplicated like SAMPLE).

The base of ``rig.sim.firmware.SimRigController``; supervision and commands build on it.
"""

from __future__ import annotations

import logging
import time

import can
import numpy as np
from pzdrig.rig.protocol.dbc import load_database
from pzdrig.rig.sim.fastframe import FastFrameEncoder
from pzdrig.rig.sim.faults import FaultInjector
from pzdrig.rig.sim.firmware_params import CAN_ERR_CRTL, FirmwareParams
from pzdrig.rig.sim.plant import SR_CURR, SR_F, SR_TEMP, SR_V, SR_VOLT, SR_X, SR_XREF, Plant
from pzdrig.rig.sim.sensors import SensorModel

log = logging.getLogger("pzdrig.rig.sim.firmware")  # the firmware's one logger, whichever layer logs


class FirmwareStream:
    """Clock, bus I/O and the SAMPLE stream of the simulated firmware. ``bus`` is any python-can bus."""

    def __init__(
        self,
        bus: can.BusABC,
        plant: Plant,
        sensors: SensorModel,
        faults: FaultInjector,
        params: FirmwareParams | None = None,
        seed: int | None = None,
    ) -> None:
        self.bus = bus
        self.plant = plant
        self.sensors = sensors
        self.faults = faults
        self.params = params or FirmwareParams()
        self.db = load_database()
        self._msg = {m.name: m for m in self.db.messages}
        self._sample_encoder = FastFrameEncoder(self._msg["SAMPLE"])
        self._monitor_encoder = FastFrameEncoder(self._msg["SAMPLE_MONITOR"])
        self._rng = np.random.default_rng(seed)
        self.sample_counter = 0
        self.sample_rate_hz = self.params.internal_sample_rate_hz
        self.stream_enabled = False
        self.monitor_enabled = False
        with self.plant.lock:
            self.plant.set_sampling(self.sample_rate_hz)  # the firmware's own sensor clock
        self._next_error_frame = 0.0
        self._spikes: dict[str, tuple[float, int]] = {}
        self._pending_faults: list[can.Message] = []
        self._t0 = 0.0
        self.frames_sent = 0

    def now(self) -> float:
        """The firmware's clock (s): the plant's time while running."""
        return time.monotonic() - self._t0

    # -- receive ---------------------------------------------------------------------------------
    def _receive(self, timeout: float) -> can.Message | None:
        if self.faults.get("bus_off") is not None:
            time.sleep(timeout)
            while self.bus.recv(0.0) is not None:  # bus-off: the controller hears nothing
                pass
            return None
        return self.bus.recv(timeout)

    # -- transmit --------------------------------------------------------------------------------
    def _send(self, msg: can.Message, is_sample: bool = False) -> None:
        if self.faults.get("bus_off") is not None:
            if msg.arbitration_id == self._msg["FAULT"].frame_id:
                self._pending_faults.append(msg)  # re-announced after bus-off recovery
            return
        if self._pending_faults:
            pending, self._pending_faults = self._pending_faults, []
            for frame in pending:
                self._send(frame)
        copies = 1
        drop = self.faults.get("drop_frames")
        if drop and (is_sample or drop["messages"] == "all") and self._rng.random() < drop["rate"]:
            return
        dup = self.faults.get("duplicate_frames")
        if dup and (is_sample or dup["messages"] == "all") and self._rng.random() < dup["rate"]:
            copies = 2
        for _ in range(copies):
            try:
                self.bus.send(msg)
                self.frames_sent += 1
            except can.CanError as exc:
                log.warning("sim rig: send failed: %s", exc)

    def _send_signals(self, name: str, signals: dict[str, float]) -> None:
        message = self._msg[name]
        data = message.encode(signals, strict=True)
        self._send(can.Message(arbitration_id=message.frame_id, data=data, is_extended_id=False))

    def _emit_samples(self, raw: np.ndarray) -> None:
        spike = self.faults.take_one_shot("sensor_spike")
        if spike is not None:
            self._spikes[spike["channel"]] = (float(spike["value"]), int(spike["samples"]))
        dropout = self.faults.get("sensor_dropout")
        measured, used = self.sensors.measure(
            raw[:, SR_X],
            raw[:, SR_V],
            raw[:, SR_F],
            self._spikes,
            frozenset([dropout["channel"]]) if dropout else frozenset(),
        )
        for ch, k in used.items():
            value, left = self._spikes[ch]
            if left - k > 0:
                self._spikes[ch] = (value, left - k)
            else:
                del self._spikes[ch]
        self._measured_last = {name: float(values[-1]) for name, values in measured.items()}
        self._measured_peak = {name: float(np.max(np.abs(values))) for name, values in measured.items()}
        self._temperature_last = float(raw[-1, SR_TEMP])
        n = len(raw)
        counters = (self.sample_counter + np.arange(n)) % 65536
        self.sample_counter = (self.sample_counter + n) % 65536
        if not self.stream_enabled or self.faults.get("stall_feedback") is not None:
            return
        payloads = self._sample_encoder.encode(
            sample_counter=counters,
            displacement_mm=measured["displacement"] * 1e3,
            velocity_mm_s=measured["velocity"] * 1e3,
            force_n=measured["force"],
        )
        frame_id = self._sample_encoder.frame_id
        if not self.monitor_enabled:
            for row in payloads:
                self._send(
                    can.Message(arbitration_id=frame_id, data=row.tobytes(), is_extended_id=False), is_sample=True
                )
            return
        monitor = self.sensors.measure_monitor(raw[:, SR_VOLT], raw[:, SR_CURR], raw[:, SR_XREF])
        monitor_payloads = self._monitor_encoder.encode(
            sample_counter=counters,
            stack_voltage_v=monitor["voltage"],
            stack_current_a=monitor["current"],
            displacement_setpoint_mm=monitor["setpoint"] * 1e3,
        )
        monitor_id = self._monitor_encoder.frame_id
        for monitor_row, row in zip(monitor_payloads, payloads, strict=True):
            self._send(can.Message(arbitration_id=monitor_id, data=monitor_row.tobytes(), is_extended_id=False),
                       is_sample=True)
            self._send(
                can.Message(arbitration_id=frame_id, data=row.tobytes(), is_extended_id=False), is_sample=True
            )

    def _inject_error_frames(self, now: float) -> None:
        ef = self.faults.get("error_frames")
        if not ef or self.faults.get("bus_off") is not None:
            return
        if now >= self._next_error_frame:
            self._next_error_frame = now + 1.0 / float(ef["rate_hz"])
            self._send_error_frame(CAN_ERR_CRTL)

    def _send_error_frame(self, err_class: int) -> None:
        frame = can.Message(
            arbitration_id=err_class, is_error_frame=True, is_extended_id=True, data=bytes(8), dlc=8
        )
        try:
            self.bus.send(frame)
        except can.CanError as exc:
            log.warning("sim rig: error frame not sent: %s", exc)
