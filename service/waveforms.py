"""Displacement references for streamed steps (pure numpy, SI): one point per ``dt_s``, from 0 s.

Every generator returns ``x[k] = x(k * dt_s)`` in m, starting and ending at rest where the kind
allows it (triangle: at the offset; random and multisine: faded in and out from 0 by a raised
cosine of ``fade_s``), so the rig's ramp to the first point is short and the end holds still.

- ``triangle``: constant velocity between the reversal points, each reversal rounded by a constant
  acceleration (a trapezoidal velocity profile), so |a| never exceeds the given acceleration.
- ``band_random``: seeded Gaussian white noise, band-passed in the frequency domain to
  [band_low, band_high], scaled to the r.m.s. over the whole record, then faded.
- ``multisine``: sum of equal-amplitude sines, Schroeder phases (low crest factor) or seeded random
  phases, scaled to the requested peak, then faded.
- ``resample``: a recorded displacement (time, x) linearly interpolated onto the point grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Move:
    """One rest-to-rest move of signed ``distance_m`` with a trapezoidal velocity profile."""

    start_m: float
    distance_m: float
    velocity_m_s: float      # cruise velocity (peak if the move is too short to reach it)
    acceleration_m_s2: float
    accel_s: float           # time to reach the cruise velocity, s
    cruise_s: float          # time at constant velocity, s

    @classmethod
    def plan(cls, start_m: float, distance_m: float, velocity_m_s: float, acceleration_m_s2: float) -> Move:
        length = abs(distance_m)
        if length >= velocity_m_s ** 2 / acceleration_m_s2:
            peak = velocity_m_s
            cruise = (length - velocity_m_s ** 2 / acceleration_m_s2) / velocity_m_s
        else:
            peak, cruise = math.sqrt(length * acceleration_m_s2), 0.0
        return cls(start_m, distance_m, peak, acceleration_m_s2, peak / acceleration_m_s2, cruise)

    @property
    def duration_s(self) -> float:
        return 2.0 * self.accel_s + self.cruise_s

    def position(self, t_s: np.ndarray) -> np.ndarray:
        """Position at ``t_s`` (s from the move's start, clipped to the move), m."""
        t = np.clip(t_s, 0.0, self.duration_s)
        a, ta, v, total = self.acceleration_m_s2, self.accel_s, self.velocity_m_s, self.duration_s
        s = np.where(t < ta, 0.5 * a * t ** 2,
                     np.where(t < ta + self.cruise_s, 0.5 * a * ta ** 2 + v * (t - ta),
                              abs(self.distance_m) - 0.5 * a * (total - t) ** 2))
        return self.start_m + math.copysign(1.0, self.distance_m) * s


def triangle_moves(amplitude_m: float, velocity_m_s: float, acceleration_m_s2: float, cycles: int,
                   offset_m: float = 0.0) -> list[Move]:
    """offset -> offset + A, then ``cycles`` times (+A -> -A -> +A), then back to the offset."""
    targets = [offset_m + amplitude_m] + [offset_m - amplitude_m, offset_m + amplitude_m] * cycles + [offset_m]
    moves, position = [], offset_m
    for target in targets:
        moves.append(Move.plan(position, target - position, velocity_m_s, acceleration_m_s2))
        position = target
    return moves


def play_moves(moves: list[Move], dt_s: float) -> np.ndarray:
    """The moves one after the other, sampled every ``dt_s`` (the last point is the last target), m."""
    total_s = sum(move.duration_s for move in moves)
    t = np.arange(int(math.ceil(total_s / dt_s)) + 1) * dt_s
    x = np.full(t.shape, moves[-1].start_m + moves[-1].distance_m)
    begin = 0.0
    for move in moves:
        inside = (t >= begin) & (t < begin + move.duration_s)
        x[inside] = move.position(t[inside] - begin)
        begin += move.duration_s
    return x


def constant_velocity_windows(moves: list[Move]) -> list[tuple[float, float, float]]:
    """(start_s, end_s, velocity_m_s) of every cruise phase (moves that reach their velocity)."""
    windows, begin = [], 0.0
    for move in moves:
        if move.cruise_s > 0.0:
            start = begin + move.accel_s
            windows.append((start, start + move.cruise_s, math.copysign(move.velocity_m_s, move.distance_m)))
        begin += move.duration_s
    return windows


def fade(x: np.ndarray, dt_s: float, fade_s: float) -> np.ndarray:
    """Raised-cosine fade-in and fade-out over ``fade_s`` (at most a quarter of the record each)."""
    n = min(int(round(fade_s / dt_s)), len(x) // 4)
    if n < 1:
        return x
    ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(n) / n)
    out = x.copy()
    out[:n] *= ramp
    out[-n:] *= ramp[::-1]
    out[-1] = 0.0
    return out


def band_noise(n: int, dt_s: float, band_low_hz: float, band_high_hz: float, seed: int) -> tuple[np.ndarray, float]:
    """``n`` samples every ``dt_s`` of seeded Gaussian noise kept in [band_low_hz, band_high_hz] (DC always
    removed), and its r.m.s. (0 when the band holds no frequency of the record)."""
    spectrum = np.fft.rfft(np.random.default_rng(seed).standard_normal(n))
    frequencies = np.fft.rfftfreq(n, dt_s)
    spectrum[(frequencies < band_low_hz) | (frequencies > band_high_hz)] = 0.0
    spectrum[0] = 0.0
    x = np.fft.irfft(spectrum, n)
    return x, float(np.sqrt(np.mean(x ** 2)))


def band_random(rms_m: float, band_low_hz: float, band_high_hz: float, duration_s: float, seed: int,
                dt_s: float, fade_s: float) -> np.ndarray:
    """Seeded band-limited Gaussian displacement of r.m.s. ``rms_m`` (before the fades), m."""
    x, rms = band_noise(int(round(duration_s / dt_s)) + 1, dt_s, band_low_hz, band_high_hz, seed)
    if rms == 0.0:
        raise ValueError(f"band {band_low_hz:g}..{band_high_hz:g} Hz holds no frequency of a {duration_s:g} s record")
    return fade(x * (rms_m / rms), dt_s, fade_s)


def schroeder_phases(count: int) -> np.ndarray:
    """phi_k = -pi k (k - 1) / K, k = 1..K: a flat-spectrum multisine with a low crest factor."""
    k = np.arange(1, count + 1)
    return -np.pi * k * (k - 1) / count


def multisine(amplitude_m: float, frequencies_hz: np.ndarray, phases: np.ndarray, duration_s: float, dt_s: float,
              fade_s: float) -> np.ndarray:
    """Equal-amplitude sines, scaled so that max |x| = ``amplitude_m``, then faded, m."""
    t = np.arange(int(round(duration_s / dt_s)) + 1) * dt_s
    x = np.zeros_like(t)
    for frequency, phase in zip(frequencies_hz, phases, strict=True):  # one term at a time: memory of one record
        x += np.sin(2.0 * np.pi * frequency * t + phase)
    return fade(x * (amplitude_m / float(np.max(np.abs(x)))), dt_s, fade_s)


def resample(time_s: np.ndarray, displacement_m: np.ndarray, dt_s: float) -> np.ndarray:
    """A recorded displacement on the point grid from its first time (linear interpolation), m."""
    t = np.asarray(time_s, dtype=float) - float(time_s[0])
    grid = np.arange(int(math.floor(t[-1] / dt_s + 1e-9)) + 1) * dt_s
    return np.interp(grid, t, np.asarray(displacement_m, dtype=float))


def peak_rates(x_m: np.ndarray, dt_s: float) -> tuple[float, float]:
    """Largest |velocity| (m/s) and |acceleration| (m/s^2) of the points by finite differences."""
    velocity = np.diff(x_m) / dt_s
    acceleration = np.diff(velocity) / dt_s
    return (float(np.max(np.abs(velocity))) if len(velocity) else 0.0,
            float(np.max(np.abs(acceleration))) if len(acceleration) else 0.0)


def content_above(x_m: np.ndarray, dt_s: float, frequency_hz: float) -> float:
    """R.m.s. of the part of ``x_m`` (mean removed) above ``frequency_hz``, as a fraction of its r.m.s."""
    centred = x_m - float(np.mean(x_m))
    spectrum = np.fft.rfft(centred)
    power = np.abs(spectrum) ** 2
    total = float(power.sum())
    if total == 0.0:
        return 0.0
    return math.sqrt(float(power[np.fft.rfftfreq(len(x_m), dt_s) > frequency_hz].sum()) / total)
