"""Piezo amplifier output stage (PZA-150 class): slew-rate limit and a current limit against the stack.

The output follows its target (setpoint when ON, 0 V when OFF: discharged) with a small-signal time
constant, but never faster than ``min(slew_v_per_s, current_limit_a / C_stack)``; the output current
is i = C dV/dt. Flags say whether the output is slewing and whether the current limit is active.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pzdrig.numba_cache import cached_njit

AM_TAU, AM_I_MAX = range(2)
# state: output voltage, current, flags
AMS_V, AMS_I, AMS_SLEWING, AMS_ILIMIT = range(4)
N_AMP_STATE = 4


@dataclass(frozen=True)
class AmplifierParams:
    small_signal_time_constant_s: float = 0.0002
    current_limit_a: float = 0.25  # -> 35.7 kV/s into 7 uF
    default_slew_v_per_s: float = 10_000.0
    min_voltage_v: float = -20.0
    max_voltage_v: float = 150.0

    def as_array(self) -> np.ndarray:
        return np.array([self.small_signal_time_constant_s, self.current_limit_a])


@cached_njit
def amplifier_step(st, am, target_v, slew_v_per_s, capacitance_f, dt):
    """Advance the output by dt towards target_v; returns the output voltage (V)."""
    v = st[AMS_V]
    rate = (target_v - v) / am[AM_TAU]
    i_rate = am[AM_I_MAX] / capacitance_f
    limit = min(slew_v_per_s, i_rate)
    st[AMS_SLEWING] = 0.0
    st[AMS_ILIMIT] = 0.0
    if abs(rate) > limit:
        rate = limit if rate > 0 else -limit
        st[AMS_SLEWING] = 1.0
        if i_rate <= slew_v_per_s:
            st[AMS_ILIMIT] = 1.0
    # do not overshoot the target within one step
    new_v = v + rate * dt
    if (target_v - v) * (target_v - new_v) < 0.0:
        new_v = target_v
        rate = (new_v - v) / dt
    st[AMS_V] = new_v
    st[AMS_I] = capacitance_f * rate
    return new_v
