"""Interlocks: host-side limits and fault detection; every trip -> safe state + a recorded Fault.

Checks (all cheap; ``check_sample`` runs on the CAN reader thread for every SAMPLE):

| code | trips when | reaction |
|---|---|---|
| STROKE_LIMIT / FORCE_LIMIT / VELOCITY_LIMIT | abs(sample) > limit | ESTOP |
| TEMPERATURE_LIMIT | RIG_STATUS damper temperature > limit | ESTOP |
| SUPPLY_PRESSURE_LOW | running and supply pressure < limit (if limit > 0) | RAMP_TO_NEUTRAL |
| SENSOR_SPIKE | a channel changes by more than its *_jump_limit between consecutive samples | ESTOP |
| SENSOR_FROZEN | a channel repeats the identical value frozen_sensor_samples times (noise stopped) | ESTOP |
| COUNTER_GAP / COUNTER_DUPLICATE | sample counter is not previous + 1 (mod 65536) | RAMP_TO_NEUTRAL |
| FRAME_INVALID | a feedback frame cannot be decoded | RAMP_TO_NEUTRAL |
| STALE_FEEDBACK | no SAMPLE for max(N periods, floor) while streaming, or no RIG_STATUS for status_timeout_s | ESTOP |
| BUS_ERROR / READER_DEAD / HEARTBEAT_DEAD | link reports it | ESTOP |
| AMPLIFIER_LOST / AMPLIFIER_FAULT / VOLTAGE_LIMIT | amplifier link/poll reports it | RAMP_TO_NEUTRAL |
| LISTENER_ERROR | a sample listener raised | RAMP_TO_NEUTRAL |
| SETPOINT_STREAM_DEAD | the setpoint streamer died, failed to send or heard no SETPOINT_STATUS | RAMP_TO_NEUTRAL |
| MONITOR_GAP | a SAMPLE came without its SAMPLE_MONITOR (monitor on) | none: recorded by ``note`` |
| MONITOR_LOST | MONITOR_LOST_SAMPLES SAMPLEs in a row without it | RAMP_TO_NEUTRAL |
| rig FAULT frame or new RIG_STATUS fault bit | rig reports a fault | the rig acted itself; HOLD if its action was NONE |

Every reaction also takes the amplifier to 0 V with the output off (done by the owner's ``trip``).
A code trips once and stays latched until ``reset()``; repeats while latched are only counted.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from enum import IntEnum

from pzdrig.rig.config import RigLimits
from pzdrig.rig.protocol.enums import RIG_FAULT_NAMES, FaultAction, RigState
from pzdrig.rig.records import Fault, FaultCode

HOST, RIG = "host", "rig"


class Reaction(IntEnum):
    """What the actuator is told on a trip (the amplifier always goes to 0 V)."""

    NONE = 0
    HOLD = 1
    RAMP_TO_NEUTRAL = 2
    ESTOP = 3


REACTIONS: dict[str, Reaction] = {
    FaultCode.STROKE_LIMIT: Reaction.ESTOP,
    FaultCode.FORCE_LIMIT: Reaction.ESTOP,
    FaultCode.VELOCITY_LIMIT: Reaction.ESTOP,
    FaultCode.TEMPERATURE_LIMIT: Reaction.ESTOP,
    FaultCode.STALE_FEEDBACK: Reaction.ESTOP,
    FaultCode.BUS_ERROR: Reaction.ESTOP,
    FaultCode.READER_DEAD: Reaction.ESTOP,
    FaultCode.HEARTBEAT_DEAD: Reaction.ESTOP,
    FaultCode.ESTOP: Reaction.ESTOP,
    FaultCode.SENSOR_SPIKE: Reaction.ESTOP,
    FaultCode.SENSOR_FROZEN: Reaction.ESTOP,
    FaultCode.SUPPLY_PRESSURE_LOW: Reaction.RAMP_TO_NEUTRAL,
    FaultCode.COUNTER_GAP: Reaction.RAMP_TO_NEUTRAL,
    FaultCode.COUNTER_DUPLICATE: Reaction.RAMP_TO_NEUTRAL,
    FaultCode.FRAME_INVALID: Reaction.RAMP_TO_NEUTRAL,
    FaultCode.AMPLIFIER_LOST: Reaction.RAMP_TO_NEUTRAL,
    FaultCode.AMPLIFIER_FAULT: Reaction.RAMP_TO_NEUTRAL,
    FaultCode.VOLTAGE_LIMIT: Reaction.RAMP_TO_NEUTRAL,
    FaultCode.LISTENER_ERROR: Reaction.RAMP_TO_NEUTRAL,
    FaultCode.SETPOINT_STREAM_DEAD: Reaction.RAMP_TO_NEUTRAL,
    FaultCode.MONITOR_LOST: Reaction.RAMP_TO_NEUTRAL,
}

TripCallback = Callable[[Fault, Reaction, "float | None"], None]
"""``trip(fault, reaction, sample_host_time_s)``: put the rig in its safe state; must not raise."""

_RUNNING_STATES = frozenset({RigState.RUNNING.name, RigState.RAMPING.name})


class Interlocks:
    """Host-side interlock state machine. Thread-safe; ``check_sample`` is the hot path."""

    def __init__(self, limits: RigLimits, sample_rate_hz: float, trip: TripCallback,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._trip = trip
        self._clock = clock
        self._lock = threading.Lock()
        self._latched: set[tuple[str, str]] = set()
        self.faults: list[Fault] = []  # since the last reset()
        self.fault_history: list[Fault] = []
        self.repeats = 0
        self.samples_checked = 0
        self.samples_discarded = 0
        self.frames_missing = 0
        self.frames_duplicated = 0
        self._expected_counter: int | None = None
        self._last_values: tuple[float, float, float] | None = None
        self._same = [0, 0, 0]
        self.last_sample_time_s: float | None = None
        self.last_status_time_s: float | None = None
        self._samples_armed_at: float | None = None
        self._status_armed_at: float | None = None
        self._seen_rig_bits = 0
        self.set_limits(limits)
        self.set_sample_rate(sample_rate_hz)

    # -- configuration ---------------------------------------------------------------------------
    def set_limits(self, limits: RigLimits) -> None:
        self.limits = limits
        self._stroke_m = limits.stroke_limit_m
        self._force_n = limits.force_limit_n
        self._velocity_m_s = limits.velocity_limit_m_s
        self._jump_x = limits.displacement_jump_limit_m
        self._jump_v = limits.velocity_jump_limit_m_s
        self._jump_f = limits.force_jump_limit_n
        self._frozen_limit = limits.frozen_sensor_samples or 1 << 62

    def set_sample_rate(self, sample_rate_hz: float) -> None:
        self.sample_rate_hz = sample_rate_hz
        self.stale_sample_s = max(self.limits.stale_sample_periods / sample_rate_hz, self.limits.stale_sample_min_s)

    def expect_samples(self, sample_rate_hz: float | None) -> None:
        """Arm (rate in Hz) or disarm (None) the SAMPLE staleness check; restarts counter tracking."""
        with self._lock:
            self._expected_counter = None
            self._last_values = None
            self.last_sample_time_s = None
            if sample_rate_hz is None:
                self._samples_armed_at = None
            else:
                self.set_sample_rate(sample_rate_hz)
                self._samples_armed_at = self._clock()

    def expect_status(self, armed: bool = True) -> None:
        """Arm or disarm the RIG_STATUS staleness check."""
        self._status_armed_at = self._clock() if armed else None

    # -- checks ----------------------------------------------------------------------------------
    def check_sample(self, counter: int, host_time_s: float, displacement_m: float, velocity_m_s: float,
                     force_n: float) -> bool:
        """Check one SAMPLE; returns False if the sample must be discarded (a duplicate)."""
        self.last_sample_time_s = host_time_s
        self.samples_checked += 1
        expected = self._expected_counter
        self._expected_counter = (counter + 1) & 0xFFFF
        if expected is not None and counter != expected:
            if counter == (expected - 1) & 0xFFFF:
                self.frames_duplicated += 1
                self.samples_discarded += 1
                self.report(FaultCode.COUNTER_DUPLICATE,
                            f"sample counter {counter} repeated (expected {expected}; limit: no duplicates)",
                            float(counter), sample_time_s=host_time_s)
                return False
            missing = (counter - expected) & 0xFFFF
            self.frames_missing += missing
            self.report(FaultCode.COUNTER_GAP,
                        f"sample counter jumped from {(expected - 1) & 0xFFFF} to {counter}: {missing} frame(s) "
                        f"missing (limit 0)", float(missing), sample_time_s=host_time_s)
        if displacement_m > self._stroke_m or displacement_m < -self._stroke_m:
            self.report(FaultCode.STROKE_LIMIT,
                        f"displacement {displacement_m * 1e3:.2f} mm exceeds stroke_limit_m = ±{self._stroke_m * 1e3:.2f} mm",
                        displacement_m, sample_time_s=host_time_s)
        if force_n > self._force_n or force_n < -self._force_n:
            self.report(FaultCode.FORCE_LIMIT,
                        f"force {force_n:.0f} N exceeds force_limit_n = ±{self._force_n:.0f} N",
                        force_n, sample_time_s=host_time_s)
        if velocity_m_s > self._velocity_m_s or velocity_m_s < -self._velocity_m_s:
            self.report(FaultCode.VELOCITY_LIMIT,
                        f"velocity {velocity_m_s:.4f} m/s exceeds velocity_limit_m_s = ±{self._velocity_m_s:.4f} m/s",
                        velocity_m_s, sample_time_s=host_time_s)
        last = self._last_values
        self._last_values = (displacement_m, velocity_m_s, force_n)
        if last is not None and expected == counter:
            self._plausibility(last, displacement_m, velocity_m_s, force_n, host_time_s)
        return True

    def _plausibility(self, last: tuple[float, float, float], displacement_m: float, velocity_m_s: float,
                      force_n: float, host_time_s: float) -> None:
        """Spike (jump between consecutive samples) and frozen-channel checks."""
        same = self._same
        for index, (value, previous, jump_limit, name, unit, scale) in enumerate((
                (displacement_m, last[0], self._jump_x, "displacement", "mm", 1e3),
                (velocity_m_s, last[1], self._jump_v, "velocity", "mm/s", 1e3),
                (force_n, last[2], self._jump_f, "force", "N", 1.0))):
            change = value - previous
            if change > jump_limit or change < -jump_limit:
                self.report(FaultCode.SENSOR_SPIKE,
                            f"{name} jumped by {change * scale:.2f} {unit} in one sample "
                            f"(limit {name}_jump_limit = {jump_limit * scale:.2f} {unit})", value,
                            sample_time_s=host_time_s)
            if change == 0.0:
                same[index] += 1
                if same[index] >= self._frozen_limit:
                    self.report(FaultCode.SENSOR_FROZEN,
                                f"{name} stuck at {value * scale:.2f} {unit} for {same[index]} consecutive samples "
                                f"(limit frozen_sensor_samples = {self._frozen_limit})", value,
                                sample_time_s=host_time_s)
            else:
                same[index] = 0

    def check_status(self, state: str, fault_bits: int, supply_pressure_pa: float, damper_temperature_c: float,
                     host_time_s: float) -> None:
        """Check one RIG_STATUS."""
        self.last_status_time_s = host_time_s
        limits = self.limits
        if damper_temperature_c > limits.damper_temperature_limit_c:
            self.report(FaultCode.TEMPERATURE_LIMIT,
                        f"damper temperature {damper_temperature_c:.2f} °C exceeds damper_temperature_limit_c = "
                        f"{limits.damper_temperature_limit_c:.2f} °C", damper_temperature_c)
        if limits.supply_pressure_min_pa > 0 and state in _RUNNING_STATES and \
                supply_pressure_pa < limits.supply_pressure_min_pa:
            self.report(FaultCode.SUPPLY_PRESSURE_LOW,
                        f"supply pressure {supply_pressure_pa / 1e5:.1f} bar is below supply_pressure_min_pa = "
                        f"{limits.supply_pressure_min_pa / 1e5:.1f} bar while {state}", supply_pressure_pa)
        new_bits = fault_bits & ~self._seen_rig_bits
        self._seen_rig_bits = fault_bits  # cleared bits (after a rig reset) may trip again later
        for bit, name in RIG_FAULT_NAMES.items():
            if new_bits & (1 << bit):
                self.report(name, f"rig reports fault {name} in RIG_STATUS fault_bits 0x{fault_bits:04X} "
                            f"(rig state {state})", float(fault_bits), source=RIG, reaction=Reaction.HOLD)

    def on_rig_fault(self, name: str, action: str, fault_bits: int, value: float) -> None:
        """A FAULT frame: the rig has acted (``action``); the host zeroes the amplifier, and holds if
        the rig took no action itself."""
        self._seen_rig_bits |= fault_bits
        reaction = Reaction.HOLD if action == FaultAction.NONE.name else Reaction.NONE
        self.report(name, f"rig fault {name}: value {value:g} (wire units), rig action {action}, "
                    f"fault_bits 0x{fault_bits:04X}", value, source=RIG, reaction=reaction)

    def check_timeouts(self, now: float | None = None) -> None:
        """Staleness checks; call every few ms from a supervisor thread."""
        now = self._clock() if now is None else now
        armed = self._samples_armed_at
        if armed is not None:
            last = self.last_sample_time_s
            reference = last if last is not None else armed + 0.5  # first frame may take a while
            silence = now - reference
            if silence > self.stale_sample_s:
                what = f"no SAMPLE for {now - (last or armed):.3f} s"
                self.report(FaultCode.STALE_FEEDBACK,
                            f"{what} (limit {self.stale_sample_s:.3f} s = max({self.limits.stale_sample_periods} "
                            f"periods at {self.sample_rate_hz:g} Hz, {self.limits.stale_sample_min_s} s))", silence)
        armed = self._status_armed_at
        if armed is not None:
            last = self.last_status_time_s
            reference = last if last is not None and last > armed else armed
            silence = now - reference
            if silence > self.limits.status_timeout_s:
                self.report(FaultCode.STALE_FEEDBACK,
                            f"no RIG_STATUS for {silence:.3f} s (limit status_timeout_s = "
                            f"{self.limits.status_timeout_s:.3f} s)", silence)

    # -- recording -------------------------------------------------------------------------------
    def report(self, code: str, reason: str, value: float | None = None, *, source: str = HOST,
               reaction: Reaction | None = None, sample_time_s: float | None = None) -> Fault | None:
        """Record a fault and trip (once per latched code); returns the Fault, or None if latched."""
        key = (source, str(code))
        with self._lock:
            if key in self._latched:
                self.repeats += 1
                return None
            self._latched.add(key)
            fault = Fault(code=str(code), reason=reason, value=value, source=source, time_s=time.time())
            self.faults.append(fault)
            self.fault_history.append(fault)
        if reaction is None:
            reaction = REACTIONS.get(str(code), Reaction.RAMP_TO_NEUTRAL)
        self._trip(fault, reaction, sample_time_s)
        return fault

    def note(self, code: str, reason: str, value: float | None = None) -> Fault:
        """Record a host fault that does not trip and is not latched (a warning: MONITOR_GAP)."""
        fault = Fault(code=str(code), reason=reason, value=value, source=HOST, time_s=time.time())
        with self._lock:
            self.faults.append(fault)
            self.fault_history.append(fault)
        return fault

    @property
    def tripped(self) -> bool:
        return bool(self._latched)

    def reset(self, rig_fault_bits: int | None = None) -> None:
        """Clear latched faults; counter tracking and staleness restart. ``rig_fault_bits``: the rig's
        bits at reset time, known and not to be re-reported (they clear when hydraulics re-enable)."""
        with self._lock:
            if rig_fault_bits is not None:
                self._seen_rig_bits = rig_fault_bits
            self._latched.clear()
            self.faults = []
            self._expected_counter = None
            self._last_values = None
            self._same = [0, 0, 0]
            self.last_sample_time_s = None
            now = self._clock()
            if self._samples_armed_at is not None:
                self._samples_armed_at = now
            if self._status_armed_at is not None:
                self._status_armed_at = now
