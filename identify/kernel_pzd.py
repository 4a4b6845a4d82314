"""Grey-box PZD force kernel (numba): amplifier -> stack -> valve gap -> gap flow -> two compliant chambers.

The chain, in effective units that an identification can reach from force records (no pressure
sensor: chamber states are forces P_i = A1 (p_i - p_acc0), flows are velocities q = Q / A1):

- amplifier: output V follows the command u with time constant ``amp_tau_s``, its rate limited to
  ``amp_rate_v_s`` (slew or current limit), exact exponential per sub-step then the rate clamp;
- stack: Bouc-Wen hysteresis voltage h (dh = alpha dV - beta |dV| h - gamma dV |h|), valve closing
  fraction s = kappa (V - h) through a first-order lag ``stack_tau_s``;
- valve gap g = max(1 - s, g_min) (fraction of the open gap); flow law P2 - P1 = c_lam/g^3 q + c_turb/g^2 q|q|
  (laminar slot + orifice);
- chambers: dP1/dt = K1(x) (-v + q + G1 (P_acc - P1)), dP2/dt = K2(x) (rho v - q + G2 (P_acc - P2)),
  K1 = k1 / (1 + x/l1), K2 = k2 / (1 - x/l2) (oil compressibility, volumes changing with x); rod-volume
  compensation: an accumulator (gas spring P_acc = -k_acc l_acc) feeds the lower-pressure chamber
  through a shuttle (G1 = G (1 - sw), G2 = G sw, sw = (1 + tanh((P1 - P2)/P_sw)) / 2);
- force F = rho P2 - P1 + f0 + fc tanh(v / v_s) + b_v v  (N, F ~ +c v).

Stiff pressures: linearly implicit Euler per sub-step (at most ``coeffs[PZD_H_MAX]`` s long).

``coeffs``: [model id, number of parameters, max sub-step (s), 0, parameters at PZD_HEADER + P_*].
``state`` (float64[STATE_SIZE] of identify.kernel_layout, zeros = fresh): slots S_*.
"""

from __future__ import annotations

import math

import numpy as np

from pzdrig.numba_cache import cached_njit

PZD_MODEL_ID = 6.0
PZD_HEADER = 4
PZD_H_MAX = 2  # coeffs slot: the longest sub-step (s)
# parameter slots (coeffs[PZD_HEADER + P_*])
(P_AMP_TAU, P_AMP_RATE, P_STACK_TAU, P_HYST_ALPHA, P_HYST_BETA, P_HYST_GAMMA, P_GAP_KAPPA, P_GAP_MIN,
 P_C_LAM, P_C_TURB, P_K1, P_K2, P_L1, P_L2, P_AREA_RATIO, P_ACC_G, P_ACC_K, P_SHUTTLE, P_F0, P_FC, P_VS,
 P_BV) = range(22)
N_PZD_PARAMS = 22
# state slots
S_INIT, S_X, S_V, S_VAMP, S_H, S_CLOSE, S_P1, S_P2, S_LACC, S_F = range(10)
N_PZD_STATE = 10


@cached_njit(inline="always")
def _gap_flow(delta_p, c_l, c_t):
    """Flow q (m/s) for a force difference delta_p (N) and dq/d(delta_p)."""
    root = math.sqrt(c_l * c_l + 4.0 * c_t * abs(delta_p))
    q = 2.0 * delta_p / (c_l + root)
    return q, 1.0 / (c_l + 2.0 * c_t * abs(q))


@cached_njit
def pzd_substep(st, pp, x, v, u, h):
    """Advance the chain by h (s) to motion (x, v) with command u held; returns the force (N)."""
    # amplifier
    va = st[S_VAMP]
    va_new = u + (va - u) * math.exp(-h / pp[P_AMP_TAU])
    lim = pp[P_AMP_RATE] * h
    if va_new - va > lim:
        va_new = va + lim
    elif va - va_new > lim:
        va_new = va - lim
    # stack hysteresis (rate independent) and lag
    dv = va_new - va
    hh = st[S_H]
    hh += pp[P_HYST_ALPHA] * dv - pp[P_HYST_BETA] * abs(dv) * hh - pp[P_HYST_GAMMA] * dv * abs(hh)
    st[S_H] = hh
    st[S_VAMP] = va_new
    target = pp[P_GAP_KAPPA] * (va_new - hh)
    st[S_CLOSE] += (target - st[S_CLOSE]) * (1.0 - math.exp(-h / pp[P_STACK_TAU]))
    gap = 1.0 - st[S_CLOSE]
    if gap < pp[P_GAP_MIN]:
        gap = pp[P_GAP_MIN]
    c_l = pp[P_C_LAM] / (gap * gap * gap)
    c_t = pp[P_C_TURB] / (gap * gap)
    # chambers
    rho = pp[P_AREA_RATIO]
    k1 = pp[P_K1] / max(1.0 + x / pp[P_L1], 0.05)
    k2 = pp[P_K2] / max(1.0 - x / pp[P_L2], 0.05)
    p1 = st[S_P1]
    p2 = st[S_P2]
    p_acc = -pp[P_ACC_K] * st[S_LACC]
    sw = 0.5 * (1.0 + math.tanh((p1 - p2) / pp[P_SHUTTLE]))
    g1 = pp[P_ACC_G] * (1.0 - sw)
    g2 = pp[P_ACC_G] * sw
    q, dq = _gap_flow(p2 - p1, c_l, c_t)
    f1 = k1 * (-v + q + g1 * (p_acc - p1))
    f2 = k2 * (rho * v - q + g2 * (p_acc - p2))
    m11 = 1.0 + h * k1 * (dq + g1)
    m12 = -h * k1 * dq
    m21 = -h * k2 * dq
    m22 = 1.0 + h * k2 * (dq + g2)
    det = m11 * m22 - m12 * m21
    p1n = p1 + h * (f1 * m22 - m12 * f2) / det
    p2n = p2 + h * (m11 * f2 - m21 * f1) / det
    st[S_LACC] += (g1 * (p_acc - p1n) + g2 * (p_acc - p2n)) * h
    st[S_P1] = p1n
    st[S_P2] = p2n
    return rho * p2n - p1n + pp[P_F0] + pp[P_FC] * math.tanh(v / pp[P_VS]) + pp[P_BV] * v


@cached_njit
def pzd_step(state, coeffs, x_m, v_m_s, u, dt_s):
    """Advance to the new sample (x_m, v_m_s) over dt_s with the command u held over the step; returns
    the force (N). The first call on a fresh state (state[S_INIT] == 0) initialises it at rest: amplifier
    at u, virgin stack (h = 0), chambers at the accumulator's pressure; dt_s is then ignored."""
    pp = coeffs[PZD_HEADER:PZD_HEADER + N_PZD_PARAMS]
    if state[S_INIT] == 0.0:
        state[S_INIT] = 1.0
        state[S_X] = x_m
        state[S_V] = v_m_s
        state[S_VAMP] = u
        state[S_H] = 0.0
        state[S_CLOSE] = pp[P_GAP_KAPPA] * u
        state[S_P1] = 0.0
        state[S_P2] = 0.0
        state[S_LACC] = 0.0
        state[S_F] = pp[P_F0] + pp[P_FC] * math.tanh(v_m_s / pp[P_VS]) + pp[P_BV] * v_m_s
        return state[S_F]
    if dt_s <= 0.0:
        return state[S_F]
    nsub = max(1, int(math.ceil(dt_s / coeffs[PZD_H_MAX] - 1e-9)))
    h = dt_s / nsub
    x0 = state[S_X]
    v0 = state[S_V]
    f = 0.0
    for j in range(1, nsub + 1):
        w = j / nsub
        f = pzd_substep(state, pp, x0 + (x_m - x0) * w, v0 + (v_m_s - v0) * w, u, h)
    state[S_X] = x_m
    state[S_V] = v_m_s
    state[S_F] = f
    return f


@cached_njit
def pzd_simulate(coeffs, time_s, x_m, v_m_s, u, starts, out):
    """Concatenated records [starts[r], starts[r+1]), each from a fresh state; u[i] is the command in
    force over the interval ending at sample i."""
    state = np.zeros(16)
    for r in range(len(starts) - 1):
        state[:] = 0.0
        for i in range(starts[r], starts[r + 1]):
            dt = time_s[i] - time_s[i - 1] if i > starts[r] else 0.0
            out[i] = pzd_step(state, coeffs, x_m[i], v_m_s[i], u[i], dt)
    return out
