"""The simulated rig controller's firmware (SimRigController), on any python-can bus.

Implements every message of rig/protocol/pzdrig.dbc and the firmware rules of rig/protocol/README.md:
heartbeat watchdog (>100 ms -> HEARTBEAT_LOST, ramp to neutral, FAULT), ESTOP (latched, ramp to
neutral), hydraulics key, waveform limits (COMMAND_INVALID), run-time limits, supply pressure,
RIG_STATUS at 20 Hz and SAMPLE frames paced by the wall clock (the plant's sample clock is the
monotonic clock, so the mean rate is exact; frames go out in small batches every tick).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass

import can
import numpy as np

from rig.protocol.dbc import ESTOP_MAGIC, HYDRAULICS_ENABLE_KEY, load_database
from rig.protocol.enums import FaultAction, RigFaultCode, RigState, WaveformMode
from rig.sim.fastframe import FastFrameEncoder
from rig.sim.faults import FaultInjector
from rig.sim.plant import SR_F, SR_TEMP, SR_V, SR_X, Plant
from rig.sim.sensors import SensorModel

log = logging.getLogger(__name__)

# rig_state, fault codes (bit n of fault_bits), actions and waveform modes: plain ints of the DBC's VAL_ tables
DISABLED, ENABLED_HOLD, RUNNING, RAMPING, FAULT = map(int, (
    RigState.DISABLED, RigState.ENABLED_HOLD, RigState.RUNNING, RigState.RAMPING, RigState.FAULT))
HEARTBEAT_LOST, STROKE_LIMIT, FORCE_LIMIT, VELOCITY_LIMIT, TEMPERATURE_LIMIT = map(int, (
    RigFaultCode.HEARTBEAT_LOST, RigFaultCode.STROKE_LIMIT, RigFaultCode.FORCE_LIMIT, RigFaultCode.VELOCITY_LIMIT,
    RigFaultCode.TEMPERATURE_LIMIT))
SUPPLY_PRESSURE_LOST, ESTOP, SERVO_ERROR, COMMAND_INVALID = map(int, (
    RigFaultCode.SUPPLY_PRESSURE_LOST, RigFaultCode.ESTOP, RigFaultCode.SERVO_ERROR, RigFaultCode.COMMAND_INVALID))
ACTION_NONE, ACTION_HOLD, ACTION_RAMP, ACTION_HYDRAULICS_OFF = map(int, (
    FaultAction.NONE, FaultAction.HOLD, FaultAction.RAMP_TO_NEUTRAL, FaultAction.HYDRAULICS_OFF))
MODE_STOP, MODE_SINE, MODE_HOLD, MODE_RAMP_TO_NEUTRAL = map(int, (
    WaveformMode.STOP, WaveformMode.SINE, WaveformMode.HOLD, WaveformMode.RAMP_TO_NEUTRAL))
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
    heartbeat_timeout_s: float = 0.100
    status_period_s: float = 0.050
    tick_s: float = 0.001
    supply_pressure_min_pa: float = 150e5
    servo_error_limit_m: float = 0.010
    estop_ramp_velocity_m_s: float = 0.100  # "at the servo's limit" (bounded, documented)
    max_sample_rate_hz: float = 5000.0
    internal_sample_rate_hz: float = 1000.0  # sensor clock before SAMPLE_CONFIG (limit checks)


class SimRigController:
    """Firmware main loop on its own thread. ``bus`` is any python-can bus the host can reach."""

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
        self.limits = FirmwareLimits()
        self.db = load_database()
        self._msg = {m.name: m for m in self.db.messages}
        self._sample_encoder = FastFrameEncoder(self._msg["SAMPLE"])
        self._rng = np.random.default_rng(seed)
        self.state = DISABLED
        self.fault_bits = 0
        self.sample_counter = 0
        self.sample_rate_hz = self.params.internal_sample_rate_hz
        self.stream_enabled = False
        with self.plant.lock:
            self.plant.set_sampling(self.sample_rate_hz)  # the firmware's own sensor clock
        self._last_heartbeat: float | None = None
        self._next_status = 0.0
        self._next_error_frame = 0.0
        self._spikes: dict[str, tuple[float, int]] = {}
        self._pending_faults: list[can.Message] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = 0.0
        self.frames_sent = 0
        self.fault_log: list[tuple[float, int, int, float]] = []  # (time_s, code, action, value)
        self.error: BaseException | None = None
        self._rt_measure = [0.0, 0.0]  # (wall s in plant, plant s)

    # -- lifecycle -------------------------------------------------------------------------------
    def start(self) -> None:
        self._t0 = time.monotonic() - self.plant.time_s
        self._thread = threading.Thread(target=self._main, name="sim-rig-firmware", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def now(self) -> float:
        return time.monotonic() - self._t0

    @property
    def realtime_factor(self) -> float:
        """Plant seconds simulated per wall second spent integrating (> 1 keeps up)."""
        wall, sim = self._rt_measure
        return sim / wall if wall > 0 else 0.0

    # -- main loop -------------------------------------------------------------------------------
    def _main(self) -> None:
        try:
            while not self._stop.is_set():
                self._cycle()
                deadline = self.now() + self.params.tick_s
                while not self._stop.is_set():
                    remaining = deadline - self.now()
                    if remaining <= 0:
                        break
                    msg = self._receive(remaining)
                    if msg is not None:
                        self._handle(msg)
        except (
            Exception
        ) as exc:  # never die silently: record it, go quiet (host: stale feedback), ramp to neutral
            self.error = exc
            log.exception("sim rig firmware died; ramping to neutral, bus silent")
            with self.plant.lock:
                self.plant.ramp_to(0.0, self.plant.params.actuator.neutral_ramp_velocity_m_s)
            while not self._stop.wait(0.005):  # the hydraulics keep obeying the last (safe) command
                with self.plant.lock:
                    self.plant.advance_to(self.now())

    def _receive(self, timeout: float) -> can.Message | None:
        if self.faults.get("bus_off") is not None:
            time.sleep(timeout)
            while self.bus.recv(0.0) is not None:  # bus-off: the controller hears nothing
                pass
            return None
        return self.bus.recv(timeout)

    def _cycle(self) -> None:
        now = self.now()
        while (msg := self._receive(0.0)) is not None:
            self._handle(msg)
        t_wall = time.perf_counter()
        with self.plant.lock:
            sim_before = self.plant.time_s
            raw = self.plant.advance_to(now)
            self._rt_measure[0] += time.perf_counter() - t_wall
            self._rt_measure[1] += self.plant.time_s - sim_before
            truth = self.plant.truth()
        if self.state == RUNNING and truth["mode"] == 0:
            self.state = ENABLED_HOLD  # finite sine finished
        if self.state == RAMPING and abs(truth["reference_m"]) < 1e-12:
            self.state = ENABLED_HOLD
        if len(raw):
            self._emit_samples(raw)
        self._check_runtime(truth, now)
        self._check_watchdog(now)
        self._inject_error_frames(now)
        if now >= self._next_status:
            self._next_status = max(self._next_status + self.params.status_period_s, now)
            self._send_status(truth)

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
        for row in payloads:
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

    def on_fault_change(self, name: str, params: dict | None) -> None:
        """FaultInjector observer: immediate effects of switching a fault."""
        with self.plant.lock:
            if name == "supply_pressure_loss":
                nominal = self.plant.params.actuator.supply_pressure_nominal_pa
                self.plant.set_supply_target(float(params["pressure_pa"]) if params else nominal)
        if name == "bus_off" and params is not None:
            self._send_error_frame(CAN_ERR_BUSOFF)  # the last thing the bus hears from the controller

    # -- faults ----------------------------------------------------------------------------------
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

    # -- receive ---------------------------------------------------------------------------------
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
        except Exception as exc:  # malformed payload (wrong length etc.)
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
