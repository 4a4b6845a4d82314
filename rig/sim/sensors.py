"""Rig sensors on the sample clock: offset, Gaussian noise and quantisation (the DBC's scale).

Displacement (LVDT), velocity (velocity transducer), force (load cell), oil temperature (PT100), and
the monitor channels (amplifier output voltage and current; the displacement reference is digital:
quantised only).
Faults: a spike adds a value to the next samples of one channel; a dropout freezes a channel at
its last value (a dead sensor or a broken cable on a sample-and-hold ADC).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CHANNELS = ("displacement", "velocity", "force")


@dataclass(frozen=True)
class SensorParams:
    displacement_noise_m: float = 5e-6
    displacement_offset_m: float = 2e-5
    displacement_quantum_m: float = 1e-5  # DBC: 0.01 mm
    velocity_noise_m_s: float = 5e-4
    velocity_offset_m_s: float = 0.0
    velocity_quantum_m_s: float = 1e-4  # DBC: 0.1 mm/s
    force_noise_n: float = 3.0
    force_offset_n: float = 4.0
    force_quantum_n: float = 1.0  # DBC: 1 N
    temperature_noise_c: float = 0.02
    temperature_quantum_c: float = 0.01  # DBC: 0.01 degC
    voltage_noise_v: float = 0.02
    voltage_offset_v: float = 0.01
    voltage_quantum_v: float = 0.01  # DBC: 0.01 V
    current_noise_a: float = 2e-4
    current_offset_a: float = 0.0
    current_quantum_a: float = 1e-4  # DBC: 0.0001 A
    setpoint_quantum_m: float = 1e-5  # DBC: 0.01 mm


class SensorModel:
    """Turns noise-free plant samples into measured values (SI)."""

    def __init__(self, params: SensorParams | None = None, seed: int | None = None) -> None:
        self.params = params or SensorParams()
        self.rng = np.random.default_rng(seed)
        self._last = {name: 0.0 for name in CHANNELS}

    @staticmethod
    def _quantise(values: np.ndarray, quantum: float) -> np.ndarray:
        return np.round(values / quantum) * quantum

    def measure(
        self,
        displacement_m: np.ndarray,
        velocity_m_s: np.ndarray,
        force_n: np.ndarray,
        spikes: dict[str, tuple[float, int]] | None = None,
        dropouts: frozenset[str] = frozenset(),
    ) -> tuple[dict[str, np.ndarray], dict[str, int]]:
        """Measured channels; ``spikes`` maps channel -> (added value, samples left). Returns the
        channels and the number of spike samples consumed per channel."""
        p = self.params
        n = len(displacement_m)
        out = {
            "displacement": self._quantise(
                displacement_m + p.displacement_offset_m + self.rng.normal(0.0, p.displacement_noise_m, n),
                p.displacement_quantum_m,
            ),
            "velocity": self._quantise(
                velocity_m_s + p.velocity_offset_m_s + self.rng.normal(0.0, p.velocity_noise_m_s, n),
                p.velocity_quantum_m_s,
            ),
            "force": self._quantise(
                force_n + p.force_offset_n + self.rng.normal(0.0, p.force_noise_n, n), p.force_quantum_n
            ),
        }
        used: dict[str, int] = {}
        for name, (value, left) in (spikes or {}).items():
            k = min(left, n)
            out[name][:k] += value
            used[name] = k
        for name in CHANNELS:
            if name in dropouts:
                out[name][:] = self._last[name]
            elif n:
                self._last[name] = float(out[name][-1])
        return out, used

    def measure_monitor(self, voltage_v: np.ndarray, current_a: np.ndarray,
                        setpoint_m: np.ndarray) -> dict[str, np.ndarray]:
        """SAMPLE_MONITOR channels: stack voltage and current with offset, noise and quantisation;
        the reference quantised to the wire's 0.01 mm."""
        p = self.params
        n = len(voltage_v)
        return {
            "voltage": self._quantise(voltage_v + p.voltage_offset_v + self.rng.normal(0.0, p.voltage_noise_v, n),
                                      p.voltage_quantum_v),
            "current": self._quantise(current_a + p.current_offset_a + self.rng.normal(0.0, p.current_noise_a, n),
                                      p.current_quantum_a),
            "setpoint": self._quantise(np.asarray(setpoint_m, dtype=float), p.setpoint_quantum_m),
        }

    def temperature(self, temperature_c: float) -> float:
        p = self.params
        noisy = temperature_c + self.rng.normal(0.0, p.temperature_noise_c)
        return float(np.round(noisy / p.temperature_quantum_c) * p.temperature_quantum_c)
