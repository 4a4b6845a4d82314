"""The simulated piezo amplifier's firmware: the ASCII line protocol of rig/protocol/README.md.

``SimAmplifier`` answers one reply line per command line and drives the plant's amplifier model
(target voltage and slew). ``LineEndpoint`` assembles command lines from a byte stream (any
transport: the in-process ``pzdsim://`` port or a pty) and knows when the line hangs up: then, as at
power-up, the output goes to 0 V and OFF. Fault ``amplifier_disconnect`` makes it silent and
discharged (a pulled cable / lost supply).
"""

from __future__ import annotations

import threading

import numpy as np
from pzdrig.rig.sim.amplifier_model import AmplifierParams
from pzdrig.rig.sim.plant import Plant

IDENTITY = "PZDRIG,PZA-150,SIM{serial:05d},sim-1.0"
STAT_OUTPUT_ON, STAT_SLEWING, STAT_CURRENT_LIMIT, STAT_FAULT = 1, 2, 4, 8
SLEW_MIN_V_PER_S, SLEW_MAX_V_PER_S = 1.0, 100_000.0


class SimAmplifier:
    """Amplifier state machine. Thread-safe; ``handle`` is the whole protocol."""

    def __init__(
        self,
        plant: Plant,
        params: AmplifierParams | None = None,
        serial_number: int = 1,
        seed: int | None = None,
    ) -> None:
        self.plant = plant
        self.params = params or AmplifierParams()
        self.identity = IDENTITY.format(serial=serial_number)
        self._lock = threading.Lock()
        self._rng = np.random.default_rng(seed)
        self.setpoint_v = 0.0
        self.output_on = False
        self.slew_v_per_s = self.params.default_slew_v_per_s
        self.faults: list[tuple[int, str]] = []
        self.disconnected = False
        self._apply()

    def _apply(self) -> None:
        with self.plant.lock:
            self.plant.set_amplifier(self.setpoint_v if self.output_on else 0.0, self.slew_v_per_s)

    def power_on_reset(self) -> None:
        """Line closed / power cycled: output OFF, discharged to 0 V, setpoint 0 V."""
        with self._lock:
            self.output_on = False
            self.setpoint_v = 0.0
            self._apply()

    def set_disconnected(self, disconnected: bool) -> None:
        with self._lock:
            self.disconnected = disconnected
            if disconnected:
                self.output_on = False
                self.setpoint_v = 0.0
                self._apply()

    def handle(self, line: str) -> str | None:
        """One command line (without terminator) -> one reply line (without terminator); None if silent."""
        with self._lock:
            if self.disconnected:
                return None
            try:
                return self._dispatch(line.strip())
            except ValueError:
                return 'ERR -100,"Command error"'

    def _truth(self) -> dict:
        with self.plant.lock:
            return self.plant.truth()

    def _dispatch(self, line: str) -> str:
        head, _, arg = line.partition(" ")
        cmd = head.upper()
        arg = arg.strip()
        if cmd == "*IDN?":
            return self.identity
        if cmd == "VOLT" and arg:
            value = float(arg)
            if not (self.params.min_voltage_v <= value <= self.params.max_voltage_v):
                return 'ERR -222,"Data out of range"'
            self.setpoint_v = value
            self._apply()
            return "OK"
        if cmd == "VOLT?":
            return f"{self.setpoint_v:.3f}"
        if cmd == "OUTP" and arg.upper() in ("ON", "OFF", "1", "0"):
            self.output_on = arg.upper() in ("ON", "1")
            self._apply()
            return "OK"
        if cmd == "OUTP?":
            return "1" if self.output_on else "0"
        if cmd == "MEAS:VOLT?":
            v = self._truth()["amplifier_voltage_v"] + self._rng.normal(0.0, 0.005)
            return f"{v:.3f}"
        if cmd == "MEAS:CURR?":
            return f"{self._truth()['amplifier_current_a'] + self._rng.normal(0.0, 1e-5):.6f}"
        if cmd == "SLEW" and arg:
            value = float(arg)
            if not (SLEW_MIN_V_PER_S <= value <= SLEW_MAX_V_PER_S):
                return 'ERR -222,"Data out of range"'
            self.slew_v_per_s = value
            self._apply()
            return "OK"
        if cmd == "SLEW?":
            return f"{self.slew_v_per_s:.1f}"
        if cmd == "STAT?":
            target = self.setpoint_v if self.output_on else 0.0
            slewing = abs(target - self._truth()["amplifier_voltage_v"]) > 0.05
            current_limited = (
                slewing
                and self.params.current_limit_a / self.plant.params.piezo.capacitance_f <= self.slew_v_per_s
            )
            bits = STAT_OUTPUT_ON if self.output_on else 0
            bits |= STAT_SLEWING if slewing else 0
            bits |= STAT_CURRENT_LIMIT if current_limited else 0
            bits |= STAT_FAULT if self.faults else 0
            return str(bits)
        if cmd == "FAULT?":
            if not self.faults:
                return '0,"No fault"'
            code, text = self.faults[0]
            return f'{code},"{text}"'
        if cmd == "FAULT:CLEAR":
            self.faults.clear()
            return "OK"
        return 'ERR -100,"Command error"'


class LineEndpoint:
    """Byte stream <-> command lines for one amplifier; the transport calls feed() and hangup()."""

    MAX_LINE = 256

    def __init__(self, amplifier: SimAmplifier) -> None:
        self.amplifier = amplifier
        self._buf = bytearray()

    def feed(self, data: bytes) -> bytes:
        """Bytes from the host; returns the reply bytes (complete lines)."""
        self._buf += data
        replies = bytearray()
        while True:
            i = self._buf.find(b"\n")
            if i < 0:
                if len(self._buf) > self.MAX_LINE:
                    self._buf.clear()
                    replies += b'ERR -100,"Command error"\n'
                break
            line = bytes(self._buf[:i]).decode("ascii", errors="replace").rstrip("\r")
            del self._buf[: i + 1]
            if not line.strip():
                continue
            reply = self.amplifier.handle(line)
            if reply is not None:
                replies += reply.encode("ascii") + b"\n"
        return bytes(replies)

    def hangup(self) -> None:
        self._buf.clear()
        self.amplifier.power_on_reset()


# in-process registry for the pzdsim:// pyserial URL scheme
_REGISTRY: dict[str, LineEndpoint] = {}
_REGISTRY_LOCK = threading.Lock()


def register_endpoint(name: str, endpoint: LineEndpoint) -> None:
    with _REGISTRY_LOCK:
        if name in _REGISTRY:
            raise ValueError(f"a simulated amplifier named {name!r} is already registered")
        _REGISTRY[name] = endpoint


def unregister_endpoint(name: str) -> None:
    with _REGISTRY_LOCK:
        _REGISTRY.pop(name, None)


def lookup_endpoint(name: str) -> LineEndpoint | None:
    with _REGISTRY_LOCK:
        return _REGISTRY.get(name)
