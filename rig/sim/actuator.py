"""Servo-hydraulic actuator: reference generator, closed-loop servo with flow and force limits.

- Reference: HOLD (fixed), SINE (offset + A sin(phase), counts cycles, ends in HOLD at the offset after
  ``cycles`` if > 0; the reference first ramps to the offset), RAMP (to a target at a bounded velocity),
  STREAM (the setpoint buffer ``spbuf``, a ring of points one ``AC_SP_PERIOD`` apart, linearly
  interpolated at the plant's time; first a ramp to point 0; at the last point of a stream whose end
  is known it holds there (flag DONE), before it (more points due but not written) it holds at the
  last written point (flag DRY): the firmware trips on either flag it does not expect).
- Servo: closed-loop 2nd order (natural frequency, damping ratio) on the position error; the
  commanded actuator force m*a + F_damper is limited to +-A_piston * p_supply (force limit) and the
  velocity to the servo valve's flow limit, which scales with sqrt(p_supply / p_nominal).
- Hydraulics disabled (or no supply): the servo valve is closed and the trapped oil locks the piston.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pzdrig.numba_cache import cached_njit

MODE_HOLD, MODE_SINE, MODE_RAMP, MODE_STREAM = 0, 1, 2, 3
SP_FLAG_OK, SP_FLAG_DRY, SP_FLAG_DONE = 0, 1, 2

# parameters
AP_WN, AP_ZETA, AP_MASS, AP_AREA, AP_PS_NOM, AP_VMAX, AP_LOCK_TAU, AP_PS_TAU, AP_STROKE = range(9)
# command vector (set by the firmware)
AC_MODE, AC_AMP, AC_OMEGA, AC_OFFSET, AC_CYCLES, AC_RAMP_V, AC_RAMP_TARGET, AC_ENABLED, AC_PS_TARGET = range(9)
# setpoint stream: point period (s), points written since the reset, end known (1.0)
AC_SP_PERIOD, AC_SP_WRITTEN, AC_SP_END = range(9, 12)
N_ACT_CMD = 12
# state: position, velocity, reference, phase, cycles done, approach flag, supply pressure, force cmd,
# stream position (points since point 0, fractional), stream flag (SP_FLAG_*)
AS_X, AS_V, AS_XREF, AS_PHASE, AS_CYCLES, AS_APPROACH, AS_PS, AS_FCMD, AS_SP_POS, AS_SP_FLAG = range(10)
N_ACT_STATE = 10


@dataclass(frozen=True)
class ActuatorParams:
    natural_frequency_hz: float = 25.0
    damping_ratio: float = 0.8
    moving_mass_kg: float = 12.0
    piston_area_m2: float = 1.2e-3  # -> 25.2 kN at 210 bar
    supply_pressure_nominal_pa: float = 210e5
    velocity_limit_m_s: float = 0.5  # servo-valve flow limit at nominal supply
    lock_time_constant_s: float = 0.005
    supply_time_constant_s: float = 0.03
    stroke_limit_m: float = 0.050  # mechanical end stops +-50 mm
    neutral_ramp_velocity_m_s: float = 0.020

    @property
    def force_limit_n(self) -> float:
        return self.piston_area_m2 * self.supply_pressure_nominal_pa

    def as_array(self) -> np.ndarray:
        return np.array(
            [
                2 * math.pi * self.natural_frequency_hz,
                self.damping_ratio,
                self.moving_mass_kg,
                self.piston_area_m2,
                self.supply_pressure_nominal_pa,
                self.velocity_limit_m_s,
                self.lock_time_constant_s,
                self.supply_time_constant_s,
                self.stroke_limit_m,
            ]
        )


@cached_njit
def stream_step(st, cmd, spbuf, dt):
    """Advance the STREAM reference by dt: linear interpolation between buffered points."""
    cap = spbuf.shape[0]
    last = cmd[AC_SP_WRITTEN] - 1.0
    pos = st[AS_SP_POS] + dt / cmd[AC_SP_PERIOD]
    if pos >= last:
        pos = last
        st[AS_XREF] = spbuf[int(last) % cap]
        st[AS_SP_FLAG] = SP_FLAG_DONE if cmd[AC_SP_END] > 0.5 else SP_FLAG_DRY
        cmd[AC_MODE] = MODE_HOLD
    else:
        k = int(pos)
        w = pos - k
        st[AS_XREF] = spbuf[k % cap] * (1.0 - w) + spbuf[(k + 1) % cap] * w
    st[AS_SP_POS] = pos


@cached_njit
def reference_step(st, cmd, spbuf, dt):
    """Advance the position reference by dt according to the command vector (``spbuf``: STREAM points)."""
    mode = int(cmd[AC_MODE])
    if mode == MODE_RAMP or ((mode == MODE_SINE or mode == MODE_STREAM) and st[AS_APPROACH] > 0.5):  # noqa: SIM109 (numba)
        if mode == MODE_RAMP:
            target = cmd[AC_RAMP_TARGET]
        elif mode == MODE_SINE:
            target = cmd[AC_OFFSET]
        else:
            target = spbuf[0]
        step = cmd[AC_RAMP_V] * dt
        err = target - st[AS_XREF]
        if abs(err) <= step:
            st[AS_XREF] = target
            if mode != MODE_RAMP:
                st[AS_APPROACH] = 0.0
                st[AS_PHASE] = 0.0
                st[AS_SP_POS] = 0.0
        else:
            st[AS_XREF] += step if err > 0 else -step
    elif mode == MODE_STREAM:
        stream_step(st, cmd, spbuf, dt)
    elif mode == MODE_SINE:
        st[AS_PHASE] += cmd[AC_OMEGA] * dt
        if st[AS_PHASE] >= 2.0 * math.pi:
            st[AS_PHASE] -= 2.0 * math.pi
            st[AS_CYCLES] += 1.0
            if cmd[AC_CYCLES] > 0 and st[AS_CYCLES] >= cmd[AC_CYCLES]:
                cmd[AC_MODE] = MODE_HOLD
                st[AS_PHASE] = 0.0
        st[AS_XREF] = cmd[AC_OFFSET] + cmd[AC_AMP] * math.sin(st[AS_PHASE])


@cached_njit
def actuator_step(st, ap, cmd, damper_force_n, dt):
    """Advance the piston by dt against the damper force (N, +x pulls the rod out)."""
    st[AS_PS] += (cmd[AC_PS_TARGET] - st[AS_PS]) * dt / ap[AP_PS_TAU]
    ps = max(st[AS_PS], 0.0)
    x = st[AS_X]
    v = st[AS_V]
    if cmd[AC_ENABLED] > 0.5:
        wn = ap[AP_WN]
        a_cmd = wn * wn * (st[AS_XREF] - x) - 2.0 * ap[AP_ZETA] * wn * v
        f_cmd = ap[AP_MASS] * a_cmd + damper_force_n
        f_max = ap[AP_AREA] * ps
        if f_cmd > f_max:
            f_cmd = f_max
        elif f_cmd < -f_max:
            f_cmd = -f_max
        st[AS_FCMD] = f_cmd
        a = (f_cmd - damper_force_n) / ap[AP_MASS]
        v += a * dt
        vmax = ap[AP_VMAX] * math.sqrt(ps / ap[AP_PS_NOM])
        if v > vmax:
            v = vmax
        elif v < -vmax:
            v = -vmax
    else:
        st[AS_FCMD] = 0.0
        v -= v * dt / ap[AP_LOCK_TAU]
    x += v * dt
    lim = ap[AP_STROKE]
    if x > lim:
        x = lim
        v = 0.0
    elif x < -lim:
        x = -lim
        v = 0.0
    st[AS_X] = x
    st[AS_V] = v
