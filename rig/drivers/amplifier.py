"""PiezoAmplifier: the piezo stack amplifier, in SI units (V, A, V/s), over a ``SerialLink``.

Never touches ``serial.Serial``: each method is one command line and its one reply line
(``rig.protocol.amplifier_lines``). Voltages are validated against −20…150 V (and any narrower
configured limits) before anything is sent.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from pzdrig.rig.config import VOLTAGE_MAX_V, VOLTAGE_MIN_V
from pzdrig.rig.link.serial_link import SerialLink
from pzdrig.rig.protocol import amplifier_lines as lines

SLEW_MIN_V_PER_S = 1.0
SLEW_MAX_V_PER_S = 100_000.0


@dataclass(frozen=True, slots=True)
class AmplifierStatus:
    output_on: bool
    slewing: bool
    current_limited: bool
    fault_latched: bool
    bits: int


class PiezoAmplifier:
    """SCPI-style piezo amplifier (PZA-150 class)."""

    def __init__(self, link: SerialLink, voltage_min_v: float = VOLTAGE_MIN_V,
                 voltage_max_v: float = VOLTAGE_MAX_V) -> None:
        self._link = link
        self.set_voltage_limits(voltage_min_v, voltage_max_v)

    def set_voltage_limits(self, voltage_min_v: float, voltage_max_v: float) -> None:
        """Narrow the accepted voltage range (within the stack's −20…150 V)."""
        if not (VOLTAGE_MIN_V <= voltage_min_v < voltage_max_v <= VOLTAGE_MAX_V):
            raise ValueError(f"voltage limits {voltage_min_v}…{voltage_max_v} V must lie within "
                             f"{VOLTAGE_MIN_V}…{VOLTAGE_MAX_V} V, min below max")
        self.voltage_min_v, self.voltage_max_v = voltage_min_v, voltage_max_v

    def check_voltage(self, voltage_v: float) -> None:
        """Raise ValueError naming the limit unless ``voltage_min_v <= voltage_v <= voltage_max_v``."""
        if not (voltage_v >= self.voltage_min_v):  # NaN fails both
            raise ValueError(f"voltage_v = {voltage_v} V is below the limit voltage_min_v = {self.voltage_min_v} V")
        if not (voltage_v <= self.voltage_max_v):
            raise ValueError(f"voltage_v = {voltage_v} V is above the limit voltage_max_v = {self.voltage_max_v} V")

    # -- commands --------------------------------------------------------------------------------
    def identify(self) -> dict[str, str]:
        """``*IDN?`` -> manufacturer, model, serial, firmware."""
        return lines.parse_identity("*IDN?", self._link.query("*IDN?"))

    def set_voltage(self, voltage_v: float) -> None:
        """Set the voltage setpoint, V (validated first)."""
        self.check_voltage(voltage_v)
        self._command(lines.set_voltage(voltage_v))

    def voltage_setpoint_v(self) -> float:
        return lines.parse_float("VOLT?", self._link.query("VOLT?"))

    def measured_voltage_v(self) -> float:
        return lines.parse_float("MEAS:VOLT?", self._link.query("MEAS:VOLT?"))

    def measured_current_a(self) -> float:
        return lines.parse_float("MEAS:CURR?", self._link.query("MEAS:CURR?"))

    def output_on(self) -> None:
        self._command(lines.output(True))

    def output_off(self) -> None:
        """Output stage off: the amplifier discharges the stack to 0 V."""
        self._command(lines.output(False))

    def output_enabled(self) -> bool:
        return lines.parse_int("OUTP?", self._link.query("OUTP?")) == 1

    def set_slew_rate(self, slew_rate_v_per_s: float) -> None:
        """Slew-rate limit, 1…100000 V/s."""
        if not (SLEW_MIN_V_PER_S <= slew_rate_v_per_s <= SLEW_MAX_V_PER_S):
            raise ValueError(f"slew_rate_v_per_s = {slew_rate_v_per_s} V/s is outside "
                             f"{SLEW_MIN_V_PER_S:g}…{SLEW_MAX_V_PER_S:g} V/s")
        self._command(lines.set_slew_rate(slew_rate_v_per_s))

    def slew_rate_v_per_s(self) -> float:
        return lines.parse_float("SLEW?", self._link.query("SLEW?"))

    def status(self) -> AmplifierStatus:
        bits = lines.parse_int("STAT?", self._link.query("STAT?"))
        return AmplifierStatus(output_on=bool(bits & lines.STATUS_OUTPUT_ON), slewing=bool(bits & lines.STATUS_SLEWING),
                               current_limited=bool(bits & lines.STATUS_CURRENT_LIMIT),
                               fault_latched=bool(bits & lines.STATUS_FAULT_LATCHED), bits=bits)

    def fault(self) -> tuple[int, str]:
        """Oldest latched fault, ``(0, "No fault")`` if none."""
        return lines.parse_fault("FAULT?", self._link.query("FAULT?"))

    def clear_faults(self) -> None:
        self._command("FAULT:CLEAR")

    def wait_voltage_settled(self, target_v: float, tolerance_v: float = 0.5, timeout_s: float = 5.0,
                             poll_period_s: float = 0.01) -> float:
        """Poll ``MEAS:VOLT?`` until within ``tolerance_v`` of ``target_v``; returns the measured V.

        Raises TimeoutError naming target, tolerance, last reading and timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            measured = self.measured_voltage_v()
            if abs(measured - target_v) <= tolerance_v:
                return measured
            if time.monotonic() >= deadline:
                raise TimeoutError(f"amplifier voltage {measured:.3f} V did not settle within ±{tolerance_v} V "
                                   f"of {target_v} V in timeout_s = {timeout_s} s")
            time.sleep(poll_period_s)

    def zero(self) -> list[Exception]:
        """Safe state: setpoint 0 V, then output off. Tries both; returns the errors (never raises)."""
        errors: list[Exception] = []
        for command in (lines.set_voltage(0.0), lines.output(False)):
            try:
                self._command(command)
            except Exception as exc:  # noqa: BLE001 - safe state must try every step
                errors.append(exc)
        return errors

    def _command(self, command: str) -> None:
        lines.expect_ok(command, self._link.query(command))
