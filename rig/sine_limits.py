"""check_sine: a sine command against the host limits, before anything is sent."""

from __future__ import annotations

import math

from pzdrig.rig.config import RigLimits


def check_sine(limits: RigLimits, amplitude_m: float, frequency_hz: float, offset_m: float = 0.0) -> None:
    """ValueError naming the limit if the peak stroke |offset_m| + |amplitude_m| exceeds
    ``stroke_limit_m`` or the peak velocity 2·π·f·A exceeds ``velocity_limit_m_s``."""
    peak_m = abs(offset_m) + abs(amplitude_m)
    if peak_m > limits.stroke_limit_m:
        raise ValueError(f"|offset_m| + amplitude_m = {peak_m * 1e3:.2f} mm exceeds stroke_limit_m = "
                         f"{limits.stroke_limit_m * 1e3:.2f} mm")
    peak_velocity = 2 * math.pi * frequency_hz * abs(amplitude_m)
    if peak_velocity > limits.velocity_limit_m_s:
        raise ValueError(f"peak velocity 2·π·f·A = {peak_velocity:.4f} m/s exceeds velocity_limit_m_s = "
                         f"{limits.velocity_limit_m_s:.4f} m/s")
