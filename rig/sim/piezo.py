"""Piezo stack (PPA80L class): voltage -> extension with Bouc-Wen hysteresis and a first-order lag.

    s_static = d * (V - h)                          (m)
    dh/dt    = alpha*dV/dt - beta*|dV/dt|*h - gamma*dV/dt*|h|   (h in V: hysteresis voltage)
    ds/dt    = (s_static - s) / tau                 (mechanical + valve lag, a few ms)

Positive extension closes the damper's valve gap (see damper.py): more voltage -> more damping.
Range -20..150 V; capacitance (for the amplifier's current limit) in ``capacitance_f``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pzdrig.numba_cache import cached_njit

# parameter vector layout
PZ_D, PZ_ALPHA, PZ_BETA, PZ_GAMMA, PZ_TAU, PZ_CAP = range(6)
# state vector layout
PZS_H, PZS_S, PZS_V_PREV = range(3)
N_PIEZO_STATE = 3


@dataclass(frozen=True)
class PiezoParams:
    """Stack constants (SI)."""

    strain_coefficient_m_per_v: float = 0.8317e-6  # effective at the valve, incl. the stack's lever
    bouc_wen_alpha: float = 0.20  # dimensionless
    bouc_wen_beta_per_v: float = 0.010
    bouc_wen_gamma_per_v: float = 0.005
    lag_time_constant_s: float = 0.003
    capacitance_f: float = 7.0e-6

    def as_array(self) -> np.ndarray:
        return np.array(
            [
                self.strain_coefficient_m_per_v,
                self.bouc_wen_alpha,
                self.bouc_wen_beta_per_v,
                self.bouc_wen_gamma_per_v,
                self.lag_time_constant_s,
                self.capacitance_f,
            ]
        )


def initial_piezo_state(voltage_v: float = 0.0, params: PiezoParams | None = None) -> np.ndarray:
    """Virgin stack (h = 0) at rest at ``voltage_v`` (no history: extension = d*V)."""
    p = params or PiezoParams()
    return np.array([0.0, p.strain_coefficient_m_per_v * voltage_v, voltage_v])


@cached_njit
def piezo_step(st, pz, voltage_v, dt):
    """Advance the stack by dt with the present amplifier output voltage; returns extension (m)."""
    dv = voltage_v - st[PZS_V_PREV]
    h = st[PZS_H]
    h += pz[PZ_ALPHA] * dv - pz[PZ_BETA] * abs(dv) * h - pz[PZ_GAMMA] * dv * abs(h)
    st[PZS_H] = h
    st[PZS_V_PREV] = voltage_v
    s_static = pz[PZ_D] * (voltage_v - h)
    a = dt / pz[PZ_TAU]
    st[PZS_S] += (s_static - st[PZS_S]) * a / (1.0 + a)  # implicit Euler on the lag
    return st[PZS_S]


def walk_voltage(pzs: np.ndarray, pz: np.ndarray, path: tuple[float, ...]) -> None:
    """Drive the stack state ``pzs`` quasi-statically along the voltage path (V; 0.05 V steps, then
    settled), so its hysteresis holds the path's turning points."""
    v_now = float(pzs[PZS_V_PREV])
    for target in path:
        n = max(1, int(abs(target - v_now) / 0.05))
        for v in np.linspace(v_now, target, n + 1)[1:]:
            piezo_step(pzs, pz, float(v), 1.0)
        v_now = float(target)
    for _ in range(50):  # settle the lag
        piezo_step(pzs, pz, v_now, 1.0)
