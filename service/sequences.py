"""Test sequences: schema (JSON over the API, YAML/TOML from files), templates and limit checks.

Field limits that do not depend on the rig are in the schema (voltage -20..150 V, sample rate
<= 5000 Hz, 1..max steps). ``check_against_rig`` adds the rig's own limits (stroke, peak velocity
2*pi*f*A, link sample rate), a voltage switch's half period below its step's duration, and the
total duration. Every problem is a ``LimitError`` that names the field and the limit.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, model_validator

VOLTAGE_MIN_V = -20.0
VOLTAGE_MAX_V = 150.0
LINK_SAMPLE_RATE_MAX_HZ = 5000.0  # SAMPLE_CONFIG.sample_rate_hz in the DBC
MAX_STEPS = 200
CAN_BITS_PER_SAMPLE_FRAME = 135  # 8-byte classic frame, 11-bit id, worst-case bit stuffing
CAN_BUS_LOAD_BUDGET = 0.8
HALF_PERIOD_MIN_S = 0.05  # 2.5 of the engine's 20 ms loop periods
HALF_PERIOD_MAX_S = 60.0


class SineExcitation(BaseModel):
    """Sinusoidal displacement x(t) = offset + amplitude * sin(2*pi*f*t)."""

    model_config = ConfigDict(extra="forbid")
    kind: Literal["sine"] = "sine"
    frequency_hz: float = Field(gt=0.0, le=65.0, description="Hz, wire limit 65.535 Hz")
    amplitude_mm: float = Field(gt=0.0, le=300.0, description="mm, half of peak-to-peak stroke")
    offset_mm: float = Field(0.0, ge=-300.0, le=300.0, description="mm from neutral")

    @property
    def peak_velocity_mm_s(self) -> float:
        return 2.0 * math.pi * self.frequency_hz * self.amplitude_mm


class TemperatureWindow(BaseModel):
    """Wait before each step until min_c <= damper temperature <= max_c (degC)."""

    model_config = ConfigDict(extra="forbid")
    min_c: float = Field(ge=-40.0, le=150.0)
    max_c: float = Field(ge=-40.0, le=150.0)
    timeout_s: float = Field(600.0, gt=0.0, le=7200.0)

    @model_validator(mode="after")
    def _ordered(self) -> TemperatureWindow:
        if self.max_c < self.min_c:
            raise ValueError(f"max_c={self.max_c} must be >= min_c={self.min_c}")
        return self


class VoltageSwitch(BaseModel):
    """Alternate the setpoint during the step's motion: the step's voltage_v for half_period_s, then
    this voltage_v for half_period_s, and so on (from the sine command to the last recorded cycle)."""

    model_config = ConfigDict(extra="forbid")
    voltage_v: float = Field(ge=VOLTAGE_MIN_V, le=VOLTAGE_MAX_V, description="the other stack voltage, V")
    half_period_s: float = Field(ge=HALF_PERIOD_MIN_S, le=HALF_PERIOD_MAX_S,
                                 description="s at each voltage, below the step's duration")


class SequenceStep(BaseModel):
    model_config = ConfigDict(extra="forbid")
    voltage_v: float = Field(ge=VOLTAGE_MIN_V, le=VOLTAGE_MAX_V, description="piezo stack voltage, V")
    excitation: SineExcitation
    warmup_cycles: int = Field(2, ge=0, le=1000, description="cycles run but not recorded")
    cycles: int = Field(5, ge=1, le=4000, description="recorded cycles")
    voltage_switch: VoltageSwitch | None = Field(None, description="switch the voltage while the actuator runs")

    @property
    def duration_s(self) -> float:
        return (self.warmup_cycles + self.cycles) / self.excitation.frequency_hz


class Sequence(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=200)
    damper_id: str | None = Field(None, max_length=100)
    note: str = Field("", max_length=10000)
    sample_rate_hz: float = Field(1000.0, gt=0.0, le=LINK_SAMPLE_RATE_MAX_HZ,
                                  description="Hz, link limit 5000 Hz")
    temperature_window: TemperatureWindow | None = None
    steps: list[SequenceStep] = Field(min_length=1, max_length=MAX_STEPS)

    @property
    def duration_s(self) -> float:
        return sum(step.duration_s for step in self.steps)


@dataclass(frozen=True)
class RigEnvelope:
    """The rig limits a sequence is checked against (SI)."""

    stroke_m: float          # largest |offset| + amplitude from neutral
    velocity_m_s: float      # largest peak velocity
    sample_rate_hz: float    # largest sample rate the link carries


class LimitError(ValueError):
    """A sequence value beyond a limit: ``field`` (dotted path), ``limit`` and a message."""

    def __init__(self, field: str, message: str, limit: float | None) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message
        self.limit = limit

    def to_dict(self) -> dict[str, Any]:
        return {"field": self.field, "message": self.message, "limit": self.limit}


def link_sample_rate_limit_hz(bitrate_bit_s: float | None) -> float:
    """Sample-rate ceiling: the DBC's 5 kHz, lower on a slow bus (80 % load of worst-case frames)."""
    if not bitrate_bit_s:
        return LINK_SAMPLE_RATE_MAX_HZ
    return min(LINK_SAMPLE_RATE_MAX_HZ, math.floor(bitrate_bit_s * CAN_BUS_LOAD_BUDGET / CAN_BITS_PER_SAMPLE_FRAME))


def check_against_rig(sequence: Sequence, envelope: RigEnvelope, max_steps: int = MAX_STEPS,
                      max_duration_s: float = 6 * 3600.0) -> list[LimitError]:
    """All limit violations of ``sequence`` on a rig with ``envelope`` (empty list = acceptable)."""
    errors: list[LimitError] = []
    stroke_mm = envelope.stroke_m * 1e3
    velocity_mm_s = envelope.velocity_m_s * 1e3
    if sequence.sample_rate_hz > envelope.sample_rate_hz:
        errors.append(LimitError("sample_rate_hz", f"{sequence.sample_rate_hz:g} Hz exceeds the link's "
                                 f"{envelope.sample_rate_hz:g} Hz", envelope.sample_rate_hz))
    if len(sequence.steps) > max_steps:
        errors.append(LimitError("steps", f"{len(sequence.steps)} steps exceed {max_steps}", max_steps))
    for index, step in enumerate(sequence.steps):
        excitation = step.excitation
        reach_mm = abs(excitation.offset_mm) + excitation.amplitude_mm
        if reach_mm > stroke_mm:
            errors.append(LimitError(f"steps[{index}].excitation.amplitude_mm",
                                     f"|offset_mm| + amplitude_mm = {reach_mm:g} mm exceeds the actuator "
                                     f"stroke {stroke_mm:g} mm", stroke_mm))
        if excitation.peak_velocity_mm_s > velocity_mm_s:
            errors.append(LimitError(f"steps[{index}].excitation.frequency_hz",
                                     f"peak velocity 2*pi*f*A = {excitation.peak_velocity_mm_s:.1f} mm/s exceeds "
                                     f"the actuator's {velocity_mm_s:g} mm/s", velocity_mm_s))
        switch = step.voltage_switch
        if switch is not None and switch.half_period_s >= step.duration_s:
            errors.append(LimitError(f"steps[{index}].voltage_switch.half_period_s",
                                     f"{switch.half_period_s:g} s is not below the step's duration "
                                     f"(warmup_cycles + cycles) / frequency_hz = {step.duration_s:g} s",
                                     step.duration_s))
    if sequence.duration_s > max_duration_s:
        errors.append(LimitError("steps", f"total duration {sequence.duration_s:.0f} s exceeds "
                                 f"{max_duration_s:.0f} s", max_duration_s))
    return errors


def load_sequence_file(path: str | Path) -> Sequence:
    """Read a sequence from ``.yaml``/``.yml``, ``.toml`` or ``.json``."""
    path = Path(path)
    text = path.read_text()
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        data = yaml.safe_load(text)
    elif suffix == ".toml":
        data = tomllib.loads(text)
    elif suffix == ".json":
        return Sequence.model_validate_json(text)
    else:
        raise ValueError(f"{path}: unknown sequence file type {suffix!r} (use .yaml, .toml or .json)")
    return Sequence.model_validate(data)


# templates ----------------------------------------------------------------------------------------
class CharacterisationTemplate(BaseModel):
    """The source paper's characterisation: 1 Hz, 22 mm, U from min to max in N steps."""

    model_config = ConfigDict(extra="forbid")
    name: str = "characterisation"
    damper_id: str | None = None
    frequency_hz: float = Field(1.0, gt=0.0, le=65.0)
    amplitude_mm: float = Field(22.0, gt=0.0, le=300.0)
    voltage_min_v: float = Field(VOLTAGE_MIN_V, ge=VOLTAGE_MIN_V, le=VOLTAGE_MAX_V)
    voltage_max_v: float = Field(VOLTAGE_MAX_V, ge=VOLTAGE_MIN_V, le=VOLTAGE_MAX_V)
    voltage_steps: int = Field(8, ge=1, le=MAX_STEPS)
    warmup_cycles: int = Field(2, ge=0, le=1000)
    cycles: int = Field(5, ge=1, le=4000)
    sample_rate_hz: float = Field(1000.0, gt=0.0, le=LINK_SAMPLE_RATE_MAX_HZ)

    def build(self) -> Sequence:
        n = self.voltage_steps
        voltages = [self.voltage_min_v + (self.voltage_max_v - self.voltage_min_v) * i / max(n - 1, 1)
                    for i in range(n)]
        excitation = SineExcitation(frequency_hz=self.frequency_hz, amplitude_mm=self.amplitude_mm)
        return Sequence(name=self.name, damper_id=self.damper_id, sample_rate_hz=self.sample_rate_hz,
                        note=f"characterisation {self.frequency_hz:g} Hz, {self.amplitude_mm:g} mm, {n} voltages",
                        steps=[SequenceStep(voltage_v=round(v, 3), excitation=excitation,
                                            warmup_cycles=self.warmup_cycles, cycles=self.cycles)
                               for v in voltages])


class InputLagTemplate(CharacterisationTemplate):
    """The characterisation with every step switching between its voltage and ``switch_voltage_v``
    every ``half_period_s`` while the actuator runs (``voltage_switch``): the data that identify the
    input lag (identify it together with a plain characterisation, which gives the levels)."""

    name: str = "input lag"
    switch_voltage_v: float = Field(77.143, ge=VOLTAGE_MIN_V, le=VOLTAGE_MAX_V,
                                    description="the voltage every step switches to and back, V")
    half_period_s: float = Field(0.35, ge=HALF_PERIOD_MIN_S, le=HALF_PERIOD_MAX_S, description="s at each voltage")

    def build(self) -> Sequence:
        data = super().build().model_dump(mode="json")
        data["note"] += f", switching to {self.switch_voltage_v:g} V every {self.half_period_s:g} s"
        for step in data["steps"]:
            step["voltage_switch"] = {"voltage_v": self.switch_voltage_v, "half_period_s": self.half_period_s}
        return Sequence.model_validate(data)


class _SweepTemplate(BaseModel):
    """Fields every sweep template shares, and the step-list -> Sequence assembly."""

    model_config = ConfigDict(extra="forbid")
    damper_id: str | None = None
    voltages_v: list[float] = Field([0.0], min_length=1, max_length=MAX_STEPS)
    warmup_cycles: int = Field(2, ge=0, le=1000)
    cycles: int = Field(5, ge=1, le=4000)
    sample_rate_hz: float = Field(1000.0, gt=0.0, le=LINK_SAMPLE_RATE_MAX_HZ)

    def _sequence(self, name: str, amplitude_mm: float, frequencies_hz: list[float], note: str) -> Sequence:
        """One step per (voltage, frequency), voltages outermost; validated as a Sequence."""
        steps = [{"voltage_v": voltage, "warmup_cycles": self.warmup_cycles, "cycles": self.cycles,
                  "excitation": {"frequency_hz": frequency, "amplitude_mm": amplitude_mm}}
                 for voltage in self.voltages_v for frequency in frequencies_hz]
        return Sequence.model_validate({"name": name, "damper_id": self.damper_id,
                                        "sample_rate_hz": self.sample_rate_hz, "steps": steps, "note": note})


class VelocitySweepTemplate(_SweepTemplate):
    """Dyno convention: fixed stroke, frequency chosen for each peak velocity, at each voltage."""

    name: str = "velocity sweep"
    amplitude_mm: float = Field(10.0, gt=0.0, le=300.0)
    peak_velocities_mm_s: list[float] = Field([25.0, 50.0, 100.0, 200.0], min_length=1, max_length=MAX_STEPS)

    def build(self) -> Sequence:
        frequencies = [round(velocity / (2.0 * math.pi * self.amplitude_mm), 3)
                       for velocity in self.peak_velocities_mm_s]
        return self._sequence(self.name, self.amplitude_mm, frequencies,
                              f"velocity sweep at {self.amplitude_mm:g} mm")


class FrequencySweepTemplate(_SweepTemplate):
    """Fixed amplitude, a list of frequencies, at each voltage."""

    name: str = "frequency sweep"
    amplitude_mm: float = Field(5.0, gt=0.0, le=300.0)
    frequencies_hz: list[float] = Field([0.5, 1.0, 2.0, 4.0], min_length=1, max_length=MAX_STEPS)

    def build(self) -> Sequence:
        return self._sequence(self.name, self.amplitude_mm, list(self.frequencies_hz),
                              f"frequency sweep at {self.amplitude_mm:g} mm")


TEMPLATES: dict[str, type[BaseModel]] = {
    "characterisation": CharacterisationTemplate,
    "input-lag": InputLagTemplate,
    "velocity-sweep": VelocitySweepTemplate,
    "frequency-sweep": FrequencySweepTemplate,
}
