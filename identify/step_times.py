"""Rise times of a force after a command step: t63 and t90 (s), from the step to 63 % / 90 % of the change.

The levels are the mean force over ``window_s`` just before the step and just before ``end_s`` (the end
of the constant-velocity stroke the step lies in); the time is interpolated linearly between samples
at the first crossing of the level.
"""

from __future__ import annotations

import numpy as np


def _crossing(t: np.ndarray, f: np.ndarray, level: float, rising: bool) -> float:
    past = f >= level if rising else f <= level
    idx = np.flatnonzero(past)
    if len(idx) == 0:
        return float("nan")
    k = int(idx[0])
    if k == 0:
        return float(t[0])
    f0, f1 = f[k - 1], f[k]
    w = 0.0 if f1 == f0 else (level - f0) / (f1 - f0)
    return float(t[k - 1] + w * (t[k] - t[k - 1]))


def force_step_times(time_s: np.ndarray, force_n: np.ndarray, step_s: float, end_s: float,
                     window_s: float = 0.02) -> dict[str, float]:
    """t63_s, t90_s after the step at ``step_s`` (s), levels from ``window_s`` before the step and before
    ``end_s``; also the levels (N). NaN if the force never reaches a level."""
    t = np.asarray(time_s, float)
    f = np.asarray(force_n, float)
    before = f[(t >= step_s - window_s) & (t < step_s)]
    after = f[(t >= end_s - window_s) & (t < end_s)]
    if len(before) == 0 or len(after) == 0:
        raise ValueError(f"no samples in the {window_s} s windows before {step_s} s and {end_s} s")
    f_before, f_after = float(np.mean(before)), float(np.mean(after))
    rising = f_after > f_before
    seg = (t >= step_s) & (t < end_s)
    out = {"force_before_n": f_before, "force_after_n": f_after}
    for name, frac in (("t63_s", 0.632), ("t90_s", 0.9)):
        out[name] = _crossing(t[seg], f[seg], f_before + frac * (f_after - f_before), rising) - step_s
    return out
