"""numba-compiled force kernels for every model, one step at a time (``step``) or over whole records.

``step(state, coeffs, x_m, v_m_s, u, dt_s) -> force_n``: the layouts of ``coeffs`` and ``state`` are in
``identify.kernel_layout`` (``param``, ``make_state``), the hysteretic variable z in
``identify.kernel_hysteresis`` and spencer-scaled's amplitude tracker in ``identify.kernel_amplitudes``;
their public names are importable from here too. For n = 1 and 2 the z update is the exact flow over the
displacement increment (tanh/tan), otherwise backward Euler; the Spencer y branch is the trapezoidal
rule (A-stable).
"""

from __future__ import annotations

import numpy as np
from pzdrig.identify.kernel_amplitudes import REVERSAL_FRACTION, track_amplitudes
from pzdrig.identify.kernel_hysteresis import z_flow1, z_flow2, z_step, z_update
from pzdrig.identify.kernel_layout import BLOCK, HEADER, MAX_KNOTS, MODEL_IDS, STATE_SIZE, make_state, param

from pzdrig.numba_cache import cached_njit

__all__ = [
    "BLOCK", "HEADER", "MAX_KNOTS", "MODEL_IDS", "PREFIX_SUBSTEP_FACTOR", "REVERSAL_FRACTION", "STATE_SIZE",
    "make_state", "param", "simulate_records", "simulate_window", "step", "track_amplitudes", "z_flow1",
    "z_flow2", "z_step", "z_update",
]


@cached_njit
def step(state, coeffs, x_m, v_m_s, u, dt_s):
    """Advance the model by dt_s to the new sample (x_m, v_m_s, u) and return the force (N).

    The first call on a fresh state only initialises it (no history) and returns the force there.
    """
    model = int(coeffs[0])
    tau = coeffs[2]
    if state[0] == 0.0:
        state[0] = 1.0
        state[1] = x_m
        state[2] = v_m_s
        state[3] = u
        state[4] = x_m
        state[5] = 0.0
        state[6:] = 0.0
        state[11] = x_m
        dt_s = 0.0
    x0 = state[1]
    v0 = state[2]
    y = state[4]
    z = state[5]
    u_eff = state[3]
    if tau > 0.0 and dt_s > 0.0:
        u_eff += (u - u_eff) * (1.0 - np.exp(-dt_s / tau))
    else:
        u_eff = u
    dx = x_m - x0
    force = 0.0
    if model == 0:
        force = param(coeffs, 0, u_eff) * v_m_s + param(coeffs, 1, u_eff)
    elif model == 1:
        sgn = 1.0 if v_m_s > 0.0 else (-1.0 if v_m_s < 0.0 else 0.0)
        force = param(coeffs, 0, u_eff) * sgn + param(coeffs, 1, u_eff) * v_m_s + param(coeffs, 2, u_eff)
    elif model == 2:
        sgn = 1.0 if x_m > 0.0 else (-1.0 if x_m < 0.0 else 0.0)
        force = (param(coeffs, 0, u_eff) * v_m_s + param(coeffs, 1, u_eff) * x_m
                 + param(coeffs, 2, u_eff) * np.tanh(param(coeffs, 3, u_eff) * v_m_s
                                                     + param(coeffs, 4, u_eff) * sgn)
                 + param(coeffs, 5, u_eff))
    elif model == 3:
        big_a = param(coeffs, 3, u_eff)
        gfrac = param(coeffs, 4, u_eff)
        n = param(coeffs, 5, u_eff)
        nsub = 1
        if n != 2.0 and n != 1.0:
            ref = coeffs[5] if coeffs[5] > 0.0 else big_a
            nsub = min(1 + int(abs(dx) * ref / coeffs[3]), int(coeffs[4]))
        for _j in range(nsub):
            z, _dz = z_step(z, dx / nsub, big_a, gfrac, n)
        force = (param(coeffs, 0, u_eff) * v_m_s + param(coeffs, 1, u_eff) * x_m
                 + param(coeffs, 2, u_eff) * z + param(coeffs, 6, u_eff))
    else:
        alpha = param(coeffs, 0, u_eff)
        c0 = param(coeffs, 1, u_eff)
        k0 = param(coeffs, 2, u_eff)
        c1 = param(coeffs, 3, u_eff)
        k1 = param(coeffs, 4, u_eff)
        big_a = param(coeffs, 5, u_eff)
        gfrac = param(coeffs, 6, u_eff)
        n = param(coeffs, 7, u_eff)
        f0 = param(coeffs, 8, u_eff)
        if model == 5:
            # spencer-scaled: parameters scale with the running stroke amplitude X and velocity amplitude V
            # of the last half-cycle (see track_amplitudes); the current |x|, |v| cover the first stroke
            track_amplitudes(state, x_m, v_m_s)
            amp = max(state[6], abs(x_m), 1e-9)
            v_amp = max(state[7], abs(v_m_s), 1e-9)
            v_rel = param(coeffs, 11, u_eff) / v_amp
            c_unscaled = c0 + c1
            c1 *= v_rel ** param(coeffs, 9, u_eff)
            c0 *= v_rel ** param(coeffs, 14, u_eff)
            x_rel = param(coeffs, 12, u_eff) / amp
            # direction-dependent pre-yield slope (the two chambers differ): A (1 + a_dir d), d = +-1 the
            # direction of travel from the tracker (robust to velocity noise around a reversal)
            travel = state[10]
            a_dir_scale = 1.0
            if travel != 0.0:
                a_dir_scale = 1.0 + param(coeffs, 20, u_eff) * (1.0 if travel > 0.0 else -1.0)
            alpha_a_scale = v_rel ** param(coeffs, 13, u_eff) * x_rel ** param(coeffs, 10, u_eff) * a_dir_scale
            alpha *= v_rel ** param(coeffs, 13, u_eff)
            big_a *= x_rel ** param(coeffs, 10, u_eff) * a_dir_scale
            k_scale = x_rel ** param(coeffs, 15, u_eff)
            k0 *= k_scale
            k1 *= k_scale
            # a frozen rate (coeffs[5], fitting) is for X = x_ref, V = v_ref: scale it to this motion
            rate_scale = max(alpha_a_scale, k_scale) * c_unscaled / (c0 + c1)
        else:
            rate_scale = 1.0
            x_rel = 1.0
        csum = c0 + c1
        # sub-steps keep h * (k0 + alpha A) / (c0 + c1) (the y-branch rate) below the criterion
        rate = coeffs[5] * rate_scale if coeffs[5] > 0.0 else (k0 + alpha * big_a) / csum
        nsub = min(1 + int(dt_s * rate / coeffs[3]), int(coeffs[4]))
        if n != 2.0 and n != 1.0:
            nsub = min(max(nsub, 1 + int(abs(dx) * big_a / coeffs[3])), int(coeffs[4]))
        h = dt_s / nsub
        for j in range(1, nsub + 1):
            w = j / nsub
            xa = x0 + dx * (j - 1) / nsub
            va = v0 + (v_m_s - v0) * (j - 1) / nsub
            xs = x0 + dx * w
            vs = v0 + (v_m_s - v0) * w
            ds_x = dx / nsub
            # trapezoidal rule in y with the exact z map:
            # y1 = y0 + h/2 (f(y0, z0, xa, va) + f(y1, z1, xs, vs)),  f = (alpha z + c0 v + k0 (x - y)) / csum
            y0 = y
            f_a = (alpha * z + c0 * va + k0 * (xa - y0)) / csum
            y1 = y0 + h * f_a
            z1 = z
            for _it in range(6):
                z1, dz_dds = z_step(z, ds_x - (y1 - y0), big_a, gfrac, n)
                r = y1 - y0 - 0.5 * h * (f_a + (alpha * z1 + c0 * vs + k0 * (xs - y1)) / csum)
                dr = 1.0 + 0.5 * h * (k0 + alpha * dz_dds) / csum
                y_new = y1 - r / dr
                if abs(y_new - y1) < 1e-14:
                    y1 = y_new
                    break
                y1 = y_new
            z1, _dz = z_step(z, ds_x - (y1 - y0), big_a, gfrac, n)
            y = y1
            z = z1
        ydot = (alpha * z + c0 * v_m_s + k0 * (x_m - y)) / csum
        force = c1 * ydot + k1 * x_m + f0
        if model == 5:
            # position-dependent force scale along the stroke, different on the two branches (z = +-1):
            # c1 ydot (1 - (kappa_x + kappa_z z) x (x_ref / X)^q_kappa)
            tilt = (param(coeffs, 17, u_eff) + param(coeffs, 18, u_eff) * z) * x_m
            force -= c1 * ydot * tilt * x_rel ** param(coeffs, 19, u_eff)
            # force lag (first order, time constant tau_f(u)): exact for a force linear over the step
            raw = force
            tau_f = param(coeffs, 16, u_eff)
            if tau_f > 0.0 and dt_s > 0.0:
                e = np.exp(-dt_s / tau_f)
                force = (e * state[8] + (1.0 - e) * state[9]
                         + (raw - state[9]) * (1.0 - tau_f / dt_s * (1.0 - e)))
            state[8] = force
            state[9] = raw
            # inertia of the fluid and moving parts: m_eff dv/dt (finite difference over the step)
            if dt_s > 0.0:
                force += param(coeffs, 21, u_eff) * (v_m_s - v0) / dt_s
    state[1] = x_m
    state[2] = v_m_s
    state[3] = u_eff
    state[4] = y
    state[5] = z
    return force


@cached_njit
def simulate_records(coeffs, time_s, x_m, v_m_s, u, starts, out):
    """Simulate concatenated records; record r is [starts[r], starts[r+1]); the state resets at each."""
    state = np.zeros(STATE_SIZE)
    for r in range(len(starts) - 1):
        state[:] = 0.0
        for i in range(starts[r], starts[r + 1]):
            dt = time_s[i] - time_s[i - 1] if i > starts[r] else 0.0
            out[i] = step(state, coeffs, x_m[i], v_m_s[i], u[i], dt)
    return out


PREFIX_SUBSTEP_FACTOR = 16.0  # looser sub-step criterion for the unscored history before a fit window


@cached_njit
def simulate_window(coeffs, time_s, x_m, v_m_s, u, n_prefix, out):
    """One record from a fresh state, its first ``n_prefix`` samples (the history before a fit window,
    not scored) with a PREFIX_SUBSTEP_FACTOR x looser sub-step criterion: the trapezoidal y branch and
    the exact z flow stay stable with long steps and the slow state (Spencer's y relaxes over
    (c0 + c1)/k0) is followed; the fast transients that coarse steps leave die out in the warm-up cycle."""
    coarse = coeffs.copy()
    coarse[3] *= PREFIX_SUBSTEP_FACTOR
    state = np.zeros(STATE_SIZE)
    for i in range(len(time_s)):
        dt = time_s[i] - time_s[i - 1] if i > 0 else 0.0
        out[i] = step(state, coarse if i < n_prefix else coeffs, x_m[i], v_m_s[i], u[i], dt)
    return out
