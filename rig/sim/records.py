"""Identification records of the simulated PZD, offline: ``Plant`` driven directly (no CAN, no firmware).

Each record starts with the plant at rest at mid-stroke, the stack virgin at 0 V and the oil at
``temperature_c``; the actuator's reference follows the given displacement (linear between ticks, the
servo's own 25 Hz dynamics on top) and the amplifier's setpoint is the given command, both updated
every ``tick_s``. Samples are taken at each tick (true state, optionally through the rig's sensor
model): sample k carries the command in force over the tick that ends at it (``voltage_command_v``),
the amplifier's output (``stack_voltage_v``) and the oil temperature.

Excitation helpers return per-tick arrays (SI): band-limited random displacement, random telegraph
voltage, triangle displacement, sines.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pzdrig.rig.sim.actuator import AS_V, AS_X
from pzdrig.rig.sim.amplifier_model import AMS_V
from pzdrig.rig.sim.damper import DS_F, DS_T
from pzdrig.rig.sim.plant import Plant, PlantParams
from pzdrig.rig.sim.sensors import SensorModel

VOLTAGE_MIN_V = -20.0
VOLTAGE_MAX_V = 150.0


@dataclass(frozen=True)
class PzdRecord:
    """One record on the tick clock (SI); ``kind`` names the excitation."""

    kind: str
    time_s: np.ndarray
    displacement_m: np.ndarray
    velocity_m_s: np.ndarray
    force_n: np.ndarray
    voltage_command_v: np.ndarray
    stack_voltage_v: np.ndarray
    damper_temperature_c: np.ndarray

    def __len__(self) -> int:
        return len(self.time_s)


def simulate_record(kind: str, displacement_m: np.ndarray, voltage_command_v: np.ndarray, tick_s: float = 1e-3,
                    temperature_c: float = 40.0, noise_seed: int | None = None,
                    slew_v_per_s: float | None = None, params: PlantParams | None = None) -> PzdRecord:
    """Drive a fresh plant with the reference ``displacement_m`` and the amplifier setpoint
    ``voltage_command_v`` (one value per tick, same length >= 2, V within -20..150). Sample 0 is the
    rest state before the first tick. ``noise_seed``: None = noise-free, else the rig's sensor model
    (offset, noise, DBC quantisation) with that seed."""
    ref = np.asarray(displacement_m, float)
    cmd = np.asarray(voltage_command_v, float)
    if ref.shape != cmd.shape or ref.ndim != 1 or len(ref) < 2:
        raise ValueError(f"displacement ({ref.shape}) and voltage ({cmd.shape}) must be 1-D, equal, >= 2 long")
    if cmd.min() < VOLTAGE_MIN_V or cmd.max() > VOLTAGE_MAX_V:
        raise ValueError(f"voltage_command_v outside {VOLTAGE_MIN_V}..{VOLTAGE_MAX_V} V")
    p = params or PlantParams(initial_temperature_c=temperature_c)
    plant = Plant(p)
    slew = float(slew_v_per_s or p.amplifier.default_slew_v_per_s)
    n = len(ref)
    out = np.empty((n, 5))
    with plant.lock:
        plant.set_enabled(True)
        plant.set_sampling(0.0)
        half = 0.5 * plant.dt
        out[0] = (plant.acs[AS_X], plant.acs[AS_V], plant.ds[DS_F], plant.ams[AMS_V], plant.ds[DS_T])
        for k in range(1, n):
            step_m = ref[k] - ref[k - 1]
            plant.ramp_to(float(ref[k]), max(abs(step_m) / tick_s, 1e-9))
            plant.set_amplifier(float(cmd[k]), slew)
            plant.advance_to(k * tick_s + half)
            out[k] = (plant.acs[AS_X], plant.acs[AS_V], plant.ds[DS_F], plant.ams[AMS_V], plant.ds[DS_T])
    x, v, f = out[:, 0], out[:, 1], out[:, 2]
    if noise_seed is not None:
        measured, _ = SensorModel(seed=noise_seed).measure(x, v, f)
        x, v, f = measured["displacement"], measured["velocity"], measured["force"]
    command = cmd.copy()
    command[0] = 0.0  # at rest before the first tick: the stack is virgin at 0 V
    return PzdRecord(kind, np.arange(n) * tick_s, x.copy(), v.copy(), f.copy(), command, out[:, 3].copy(),
                     out[:, 4].copy())


def _ramp_in(n: int, n_ramp: int) -> np.ndarray:
    w = np.ones(n)
    n_ramp = min(n_ramp, n)
    w[:n_ramp] = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, n_ramp))
    return w


def random_displacement(rms_m: float, band_low_hz: float, band_high_hz: float, duration_s: float, seed: int,
                        tick_s: float = 1e-3, ramp_s: float = 0.5) -> np.ndarray:
    """Band-limited random displacement (flat spectrum in the band, random phases), ``rms_m`` r.m.s.
    after a raised-cosine ramp-in of ``ramp_s`` from 0."""
    n = int(round(duration_s / tick_s)) + 1
    rng = np.random.default_rng(seed)
    freqs = np.fft.rfftfreq(n, tick_s)
    spec = np.where((freqs >= band_low_hz) & (freqs <= band_high_hz), 1.0, 0.0) * np.exp(
        2j * np.pi * rng.random(len(freqs)))
    x = np.fft.irfft(spec, n)
    x *= rms_m / np.sqrt(np.mean(x**2))
    return (x - x[0]) * _ramp_in(n, int(ramp_s / tick_s))


def telegraph_voltage(duration_s: float, seed: int, mean_dwell_s: float, levels_v: tuple[float, ...] | None = None,
                      tick_s: float = 1e-3) -> np.ndarray:
    """Random telegraph command: every tick a new level with probability tick_s / mean_dwell_s (1: a new
    level every tick), drawn from ``levels_v`` or, if None, uniformly in -20..150 V."""
    n = int(round(duration_s / tick_s)) + 1
    rng = np.random.default_rng(seed)
    switch = rng.random(n) < min(1.0, tick_s / mean_dwell_s)
    draws = (rng.choice(np.asarray(levels_v, float), n) if levels_v
             else rng.uniform(VOLTAGE_MIN_V, VOLTAGE_MAX_V, n))
    idx = np.maximum.accumulate(np.where(switch, np.arange(n), 0))
    return draws[idx]


def triangle_displacement(amplitude_m: float, velocity_m_s: float, duration_s: float,
                          tick_s: float = 1e-3) -> np.ndarray:
    """Triangle about 0 at constant |velocity| (starts at 0, rising)."""
    t = np.arange(int(round(duration_s / tick_s)) + 1) * tick_s
    period = 4.0 * amplitude_m / velocity_m_s
    phase = (t / period + 0.25) % 1.0
    return amplitude_m * (1.0 - 4.0 * np.abs(phase - 0.5))


def sine_displacement(amplitude_m: float, frequency_hz: float, duration_s: float, tick_s: float = 1e-3,
                      ramp_s: float = 0.3) -> np.ndarray:
    """A sin(2 pi f t) with a raised-cosine ramp-in of ``ramp_s``."""
    t = np.arange(int(round(duration_s / tick_s)) + 1) * tick_s
    return amplitude_m * np.sin(2 * np.pi * frequency_hz * t) * _ramp_in(len(t), int(ramp_s / tick_s))


def step_voltage_on_triangle(amplitude_m: float, velocity_m_s: float, low_v: float, high_v: float,
                             tick_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Triangle motion (two periods) with the command stepping low -> high -> low in the middle of each
    constant-velocity stroke after the first period. Returns (displacement, command, step tick indices)."""
    period = 4.0 * amplitude_m / velocity_m_s
    x = triangle_displacement(amplitude_m, velocity_m_s, 2.0 * period, tick_s)
    u = np.full(len(x), low_v)
    # strokes of the second period: rising through 0 at t = period, falling through 0 at 1.5 period
    k_up = int(round(period / tick_s))
    k_down = int(round(1.5 * period / tick_s))
    u[k_up:k_down] = high_v
    return x, u, [k_up, k_down]


def identification_records(duration_s: float = 8.0, seed: int = 0, noise: bool = True,
                           tick_s: float = 1e-3) -> list[PzdRecord]:
    """A training set: band-limited random motion (5 mm r.m.s., 0.2..10 Hz) under random telegraph
    commands with mean dwells 1, 10 and 50 ms; voltage steps -20 <-> 150 V on triangles at 0.03 and
    0.15 m/s (20 mm); 1.5 Hz, 10 mm sines at -20, 60 and 150 V (3 s). Sensor noise seeded from ``seed``."""
    def noise_seed(i: int) -> int | None:
        return seed * 100 + i if noise else None

    out = []
    for i, dwell in enumerate((0.001, 0.01, 0.05)):
        x = random_displacement(0.005, 0.2, 10.0, duration_s, seed * 100 + 10 + i, tick_s)
        u = telegraph_voltage(duration_s, seed * 100 + 20 + i, dwell, tick_s=tick_s)
        out.append(simulate_record(f"random dwell {dwell * 1e3:g} ms", x, u, tick_s, noise_seed=noise_seed(i)))
    for i, vel in enumerate((0.03, 0.15)):
        x, u, _ = step_voltage_on_triangle(0.02, vel, VOLTAGE_MIN_V, VOLTAGE_MAX_V, tick_s)
        out.append(simulate_record(f"steps on triangle {vel:g} m/s", x, u, tick_s, noise_seed=noise_seed(5 + i)))
    for i, volts in enumerate((VOLTAGE_MIN_V, 60.0, VOLTAGE_MAX_V)):
        x = sine_displacement(0.01, 1.5, 3.0, tick_s)
        out.append(simulate_record(f"sine 1.5 Hz {volts:g} V", x, np.full(len(x), volts), tick_s,
                                   noise_seed=noise_seed(8 + i)))
    return out


def held_out_record(duration_s: float = 10.0, seed: int = 99, noise: bool = True, mean_dwell_s: float = 0.01,
                    tick_s: float = 1e-3) -> PzdRecord:
    """A validation record unlike the training set's seeds and band: 6 mm r.m.s., 0.3..12 Hz random
    motion, random telegraph command (uniform levels, ``mean_dwell_s``)."""
    x = random_displacement(0.006, 0.3, 12.0, duration_s, seed, tick_s)
    u = telegraph_voltage(duration_s, seed + 1, mean_dwell_s, tick_s=tick_s)
    return simulate_record(f"held-out random dwell {mean_dwell_s * 1e3:g} ms", x, u, tick_s,
                           noise_seed=seed if noise else None)
