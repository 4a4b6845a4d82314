"""Step input patterns (``step.input``), one class per ``kind``: ``constant`` (the default: the
step's ``voltage_v``), ``steps``, ``telegraph`` (PRBS or random telegraph) and ``random``.

``schedule(duration_s, base_voltage_v)`` is the command list ``[(time_s, voltage_v), ...]`` from the
motion's start (``service.input_patterns``), its first command at 0 s. ``limit_errors`` checks the
levels against the rig's voltage range, the times against the step's duration and the time between
commands against ``DWELL_MIN_S``. A new kind is one new class here, added to ``InputPattern``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator
from pzdrig.service import input_patterns
from pzdrig.service.sequence_limits import (
    DWELL_MIN_S,
    POINT_PERIOD_S,
    VOLTAGE_MAX_V,
    VOLTAGE_MIN_V,
    LimitError,
    RigEnvelope,
)

Commands = list[tuple[float, float]]


class InputBase(BaseModel):
    model_config = ConfigDict(extra="forbid")

    def schedule(self, duration_s: float, base_voltage_v: float, resolution_s: float = POINT_PERIOD_S) -> Commands:
        raise NotImplementedError

    def limit_errors(self, envelope: RigEnvelope, prefix: str, duration_s: float,
                     base_voltage_v: float) -> list[LimitError]:
        return self.level_errors(envelope, prefix, self.schedule(duration_s, base_voltage_v), "voltages_v")

    @staticmethod
    def level_errors(envelope: RigEnvelope, prefix: str, commands: Commands, field: str) -> list[LimitError]:
        voltages = [voltage for _, voltage in commands]
        errors = []
        if min(voltages) < envelope.voltage_min_v:
            errors.append(LimitError(f"{prefix}.{field}", f"{min(voltages):g} V is below the rig's voltage_min_v "
                                     f"{envelope.voltage_min_v:g} V", envelope.voltage_min_v))
        if max(voltages) > envelope.voltage_max_v:
            errors.append(LimitError(f"{prefix}.{field}", f"{max(voltages):g} V is above the rig's voltage_max_v "
                                     f"{envelope.voltage_max_v:g} V", envelope.voltage_max_v))
        return errors


class ConstantInput(InputBase):
    """The step's ``voltage_v`` (or ``voltage_v`` here) throughout."""

    kind: Literal["constant"] = "constant"
    voltage_v: float | None = Field(None, ge=VOLTAGE_MIN_V, le=VOLTAGE_MAX_V, description="V; default the step's")

    def schedule(self, duration_s: float, base_voltage_v: float, resolution_s: float = POINT_PERIOD_S) -> Commands:
        return [(0.0, base_voltage_v if self.voltage_v is None else self.voltage_v)]

    def limit_errors(self, envelope: RigEnvelope, prefix: str, duration_s: float,
                     base_voltage_v: float) -> list[LimitError]:
        return self.level_errors(envelope, prefix, self.schedule(duration_s, base_voltage_v), "voltage_v")


class StepsInput(InputBase):
    """The step's ``voltage_v`` from 0 s, then ``voltages_v[i]`` from ``times_s[i]`` (s from the motion start)."""

    kind: Literal["steps"] = "steps"
    times_s: list[float] = Field(min_length=1, max_length=10_000, description="switch times, s, increasing")
    voltages_v: list[float] = Field(min_length=1, max_length=10_000, description="V from each time on")

    @model_validator(mode="after")
    def _pairs(self) -> StepsInput:
        if len(self.times_s) != len(self.voltages_v):
            raise ValueError(f"times_s has {len(self.times_s)} values, voltages_v {len(self.voltages_v)}")
        if self.times_s[0] <= 0.0 or np.any(np.diff(self.times_s) <= 0.0):
            raise ValueError("times_s must be > 0 s and increase strictly")
        return self

    def schedule(self, duration_s: float, base_voltage_v: float, resolution_s: float = POINT_PERIOD_S) -> Commands:
        return input_patterns.steps(base_voltage_v, self.times_s, self.voltages_v, resolution_s)

    def limit_errors(self, envelope: RigEnvelope, prefix: str, duration_s: float,
                     base_voltage_v: float) -> list[LimitError]:
        errors = super().limit_errors(envelope, prefix, duration_s, base_voltage_v)
        if self.times_s[-1] >= duration_s:
            errors.append(LimitError(f"{prefix}.times_s", f"{self.times_s[-1]:g} s is not within the step's motion "
                                     f"({duration_s:g} s)", duration_s))
        shortest = float(np.min(np.diff([0.0, *self.times_s])))
        if shortest < DWELL_MIN_S:
            errors.append(LimitError(f"{prefix}.times_s", f"{shortest:g} s between two commands is below the "
                                     f"amplifier's minimum dwell {DWELL_MIN_S:g} s", DWELL_MIN_S))
        return errors


class TelegraphInput(InputBase):
    """Levels switched on a ``dwell_s`` grid: a PRBS between two levels, or (``random``) a seeded
    random telegraph among the levels (hold times whole multiples of dwell_s, mean 2 dwell_s)."""

    kind: Literal["telegraph"] = "telegraph"
    levels_v: list[float] = Field(min_length=2, max_length=16, description="the voltages switched between, V")
    dwell_s: float = Field(ge=0.001, le=60.0, description="slot length: shortest time at one level, s")
    random: bool = Field(False, description="random telegraph (True) or PRBS between two levels (False)")
    seed: int = Field(0, ge=0, le=2**32 - 1)

    @model_validator(mode="after")
    def _levels(self) -> TelegraphInput:
        if not self.random and len(self.levels_v) != 2:
            raise ValueError(f"a PRBS (random=false) switches between 2 levels, not {len(self.levels_v)}")
        return self

    def schedule(self, duration_s: float, base_voltage_v: float, resolution_s: float = POINT_PERIOD_S) -> Commands:
        return input_patterns.telegraph(self.levels_v, self.dwell_s, duration_s, self.random, self.seed, resolution_s)

    def limit_errors(self, envelope: RigEnvelope, prefix: str, duration_s: float,
                     base_voltage_v: float) -> list[LimitError]:
        errors = self.level_errors(envelope, prefix, [(0.0, v) for v in self.levels_v], "levels_v")
        if self.dwell_s < DWELL_MIN_S:
            errors.append(LimitError(f"{prefix}.dwell_s", f"{self.dwell_s:g} s is below the amplifier's minimum "
                                     f"dwell {DWELL_MIN_S:g} s", DWELL_MIN_S))
        return errors


class RandomInput(InputBase):
    """Band-limited random voltage: a command every ``period_s``, seeded Gaussian noise low-passed to
    ``band_high_hz``, ``rms_v`` about ``mean_v``, clipped to the stack range -20..150 V."""

    kind: Literal["random"] = "random"
    mean_v: float = Field(ge=VOLTAGE_MIN_V, le=VOLTAGE_MAX_V, description="V")
    rms_v: float = Field(gt=0.0, le=200.0, description="r.m.s. about the mean before clipping, V")
    band_high_hz: float = Field(ge=0.001, le=500.0, description="highest frequency, Hz (<= 1 / (2 period_s))")
    period_s: float = Field(0.02, ge=0.001, le=10.0, description="time between commands, s")
    seed: int = Field(0, ge=0, le=2**32 - 1)

    def schedule(self, duration_s: float, base_voltage_v: float, resolution_s: float = POINT_PERIOD_S) -> Commands:
        return input_patterns.band_random(self.mean_v, self.rms_v, self.band_high_hz, self.period_s, duration_s,
                                          self.seed, VOLTAGE_MIN_V, VOLTAGE_MAX_V, resolution_s)

    def limit_errors(self, envelope: RigEnvelope, prefix: str, duration_s: float,
                     base_voltage_v: float) -> list[LimitError]:
        errors = self.level_errors(envelope, prefix, self.schedule(duration_s, base_voltage_v), "mean_v")
        if self.period_s < DWELL_MIN_S:
            errors.append(LimitError(f"{prefix}.period_s", f"{self.period_s:g} s is below the amplifier's minimum "
                                     f"dwell {DWELL_MIN_S:g} s", DWELL_MIN_S))
        nyquist_hz = 0.5 / self.period_s
        if self.band_high_hz > nyquist_hz:
            errors.append(LimitError(f"{prefix}.band_high_hz", f"{self.band_high_hz:g} Hz is above half the command "
                                     f"rate 1 / (2 period_s) = {nyquist_hz:g} Hz", nyquist_hz))
        return errors
