"""Stack-voltage input patterns (pure numpy): command lists ``[(time_s, voltage_v), ...]`` from 0 s.

A command list starts with the command at 0 s (the voltage set and settled before the motion) and
holds only changes; times are on a grid of ``resolution_s`` (1 ms: the step loop's timing).

- ``steps``: given switch times and voltages.
- ``telegraph``: slots of ``dwell_s``; PRBS (a maximum-length 9-bit LFSR, x^9 + x^5 + 1, its start
  state from the seed) picks one of two levels per slot, or (``random``) at every slot boundary the
  level changes with probability 1/2 to another of the levels (seeded): a random telegraph whose
  hold times are whole multiples of ``dwell_s`` (mean 2 dwell_s).
- ``band_random``: a new command every ``period_s``: seeded Gaussian noise low-passed to
  ``band_high_hz``, scaled to ``rms_v`` about ``mean_v``, clipped to ``[low_v, high_v]``.
"""

from __future__ import annotations

import math

import numpy as np
from pzdrig.service.waveforms import band_noise

PRBS_ORDER = 9
PRBS_TAPS = (9, 5)  # x^9 + x^5 + 1: period 511


def changes_only(times_s: np.ndarray, voltages_v: np.ndarray, resolution_s: float) -> list[tuple[float, float]]:
    """Commands on the time grid, dropping those that repeat the voltage in force."""
    commands: list[tuple[float, float]] = []
    for time_s, voltage_v in zip(times_s, voltages_v, strict=True):
        t = round(round(float(time_s) / resolution_s) * resolution_s, 9)
        v = round(float(voltage_v), 3)
        if commands and commands[-1][1] == v:
            continue
        if commands and t <= commands[-1][0]:
            commands[-1] = (commands[-1][0], v)
            continue
        commands.append((t, v))
    return commands


def steps(start_v: float, times_s: list[float], voltages_v: list[float], resolution_s: float) -> list[tuple[float, float]]:
    return changes_only(np.array([0.0, *times_s]), np.array([start_v, *voltages_v]), resolution_s)


def prbs_bits(count: int, seed: int) -> np.ndarray:
    """``count`` bits of the 9-bit maximum-length LFSR; the start state is 1 + seed mod 511."""
    state = 1 + seed % ((1 << PRBS_ORDER) - 1)
    bits = np.empty(count, dtype=np.int8)
    for i in range(count):
        bit = ((state >> (PRBS_TAPS[0] - 1)) ^ (state >> (PRBS_TAPS[1] - 1))) & 1
        state = ((state << 1) | bit) & ((1 << PRBS_ORDER) - 1)
        bits[i] = bit
    return bits


def telegraph(levels_v: list[float], dwell_s: float, duration_s: float, random: bool, seed: int,
              resolution_s: float) -> list[tuple[float, float]]:
    slots = max(1, int(math.ceil(duration_s / dwell_s)))
    times = np.arange(slots) * dwell_s
    if not random:
        levels = np.asarray(levels_v, dtype=float)[prbs_bits(slots, seed)]
    else:
        rng = np.random.default_rng(seed)
        index = [int(rng.integers(len(levels_v)))]
        for _ in range(slots - 1):
            current = index[-1]
            if rng.random() < 0.5:
                current = (current + 1 + int(rng.integers(len(levels_v) - 1))) % len(levels_v)
            index.append(current)
        levels = np.asarray(levels_v, dtype=float)[index]
    return changes_only(times, levels, resolution_s)


def band_random(mean_v: float, rms_v: float, band_high_hz: float, period_s: float, duration_s: float, seed: int,
                low_v: float, high_v: float, resolution_s: float) -> list[tuple[float, float]]:
    n = max(2, int(math.ceil(duration_s / period_s)))
    u, rms = band_noise(n, period_s, 0.0, band_high_hz, seed)
    u = mean_v + (u * (rms_v / rms) if rms > 0.0 else np.zeros(n))  # no frequency in the band: the mean
    return changes_only(np.arange(n) * period_s, np.clip(u, low_v, high_v), resolution_s)
