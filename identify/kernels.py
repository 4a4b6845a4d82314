"""numba-compiled force kernels for every model, one step at a time or over whole records.

The coefficient vector ``coeffs`` (float64) holds the model and its input-dependent parameters:

    coeffs[0] model id (0 viscous, 1 bingham, 2 tanh, 3 bouc-wen, 4 spencer, 5 spencer-scaled)
    coeffs[1] number of base parameters P
    coeffs[2] input lag time constant tau_s (0 = no lag): du_eff/dt = (u - u_eff) / tau_s
    coeffs[3] sub-step criterion: spencer: max h (k0 + alpha A) / (c0 + c1) per sub-step;
              for n != 2 also max |A ds| per sub-step (n = 1, 2 use the exact z flow)
    coeffs[4] max sub-steps per call
    coeffs[5] if > 0: the rate (spencer, 1/s) or A (bouc-wen, 1/m) used for the sub-step count
              instead of the parameter values (keeps residuals smooth while fitting)
    coeffs[8 + 18*i : 8 + 18*(i+1)] base parameter i:
        [kind, n, knots[8], values[8]]  kind 0 constant (values[0]), 1 polynomial in u
        (values = c0, c1, c2), 2 piecewise-linear over knots (clamped outside)

The state vector (``make_state()``, float64[14]): [initialised, x_prev, v_prev, u_eff, y, z, X, V, F_lag,
F_raw, direction, x_extreme, v_max, x_extreme_prev] (spencer-scaled only from X on: X, V the stroke and
velocity amplitude of the last half-cycle (``track_amplitudes``); F_lag, F_raw the lagged and the
unlagged force of the previous step).
The hysteretic variable z is normalised to [-1, 1] (Bouc-Wen with beta + gamma = A). For n = 1 and 2 the z
update is the exact flow over the displacement increment (tanh/tan), otherwise backward Euler; the
Spencer y branch is the trapezoidal rule (A-stable).
"""

from __future__ import annotations

import numpy as np

from pzdrig.numba_cache import cached_njit

HEADER = 8
BLOCK = 18
MAX_KNOTS = 8
STATE_SIZE = 14
REVERSAL_FRACTION = 0.02  # a half-cycle ends once x retreats 2 % of the stroke amplitude from its extreme
MODEL_IDS = {"viscous": 0, "bingham": 1, "tanh": 2, "bouc-wen": 3, "spencer": 4, "spencer-scaled": 5}


def make_state() -> np.ndarray:
    """A fresh state vector for ``step`` (all zeros: the first call initialises it)."""
    return np.zeros(STATE_SIZE)


@cached_njit(inline="always")
def param(coeffs, i, u):
    """Value of base parameter i at control input u."""
    base = HEADER + BLOCK * i
    kind = coeffs[base]
    n = int(coeffs[base + 1])
    if kind == 0.0:
        return coeffs[base + 2 + MAX_KNOTS]
    if kind == 1.0:
        acc = 0.0
        for j in range(n - 1, -1, -1):
            acc = acc * u + coeffs[base + 2 + MAX_KNOTS + j]
        return acc
    knots = base + 2
    vals = base + 2 + MAX_KNOTS
    if u <= coeffs[knots]:
        return coeffs[vals]
    for j in range(1, n):
        if u <= coeffs[knots + j]:
            u0 = coeffs[knots + j - 1]
            w = (u - u0) / (coeffs[knots + j] - u0)
            return coeffs[vals + j - 1] * (1.0 - w) + coeffs[vals + j] * w
    return coeffs[vals + n - 1]


@cached_njit(inline="always")
def _abs_pow(z, n):
    a = abs(z)
    if n == 2.0:
        return a * a
    if n == 1.0:
        return a
    return a ** n


@cached_njit
def z_update(z0, ds, big_a, gamma_frac, n):
    """Backward-Euler step of dz/ds = A (1 - (1 - g + g sgn(ds z)) |z|^n); returns (z1, dz1/dds)."""
    if ds == 0.0:
        return z0, big_a * (1.0 - _abs_pow(z0, n))
    for sign in (1.0, -1.0):
        k = big_a * ((1.0 - gamma_frac) + gamma_frac * sign)  # beta + gamma*sign
        z = z0 + ds * (big_a - k * _abs_pow(z0, n))
        if sign > 0.0 and z * ds < 0.0:
            z = 0.0
        for _ in range(6):
            p = _abs_pow(z, n)
            h = z - z0 - ds * (big_a - k * p)
            dp = n * p / z if z != 0.0 else (1.0 if n == 1.0 else 0.0)
            dh = 1.0 + ds * k * dp
            if dh < 1e-3:
                dh = 1e-3
            z_new = z - h / dh
            if abs(z_new - z) < 1e-12:
                z = z_new
                break
            z = z_new
        if (z * ds >= 0.0) == (sign > 0.0) or sign < 0.0:
            # |z| <= 1 holds for the exact flow from any |z0| <= 1; clamp a diverged Newton iterate
            z = min(max(z, -1.0), 1.0)
            p = _abs_pow(z, n)
            g = big_a - k * p
            dp = n * p / z if z != 0.0 else 0.0
            dz_dds = g / max(1.0 + ds * k * dp, 1e-3)
            return z, dz_dds
    return z0, 0.0


@cached_njit
def _loading_flow(z0, s, big_a):
    """dz/ds = A (1 - z^2), z0 in (-1, 1) after a sign change or z0 >= 0, s >= 0: exact (tanh)."""
    zc = min(max(z0, -1.0 + 1e-15), 1.0 - 1e-15)
    return np.tanh(np.arctanh(zc) + big_a * s)


@cached_njit
def z_flow2(z0, ds, big_a, gamma_frac):
    """Exact flow of dz/ds = A (1 - (1 - g + g sgn(ds z)) z^2) (n = 2) over ds; returns (z1, dz/ds at z1).

    Loading (ds z >= 0): z = tanh(atanh z0 + A s). Unloading (ds z < 0) with K = A (1 - 2 g):
    tanh (K > 0), tan (K < 0) or linear (K = 0) until z crosses zero, then loading.
    """
    if ds == 0.0:
        return z0, big_a * (1.0 - z0 * abs(z0))
    sign = 1.0 if ds > 0.0 else -1.0
    s = abs(ds)
    z = z0 * sign  # mirror so that the step is a positive increment
    k = big_a * (1.0 - 2.0 * gamma_frac)
    if z < 0.0:  # unloading: dz/ds = A - K z^2
        if k < 0.0:
            q = np.sqrt(-k / big_a)
            rate = np.sqrt(-big_a * k)
            s_zero = -np.arctan(z * q) / rate
            if s < s_zero:
                z1 = np.tan(np.arctan(z * q) + rate * s) / q
                return z1 * sign, big_a - k * z1 * z1
        elif k > 0.0:
            zs = np.sqrt(big_a / k)
            rate = np.sqrt(big_a * k)
            zc = max(z / zs, -1.0 + 1e-15)
            s_zero = -np.arctanh(zc) / rate
            if s < s_zero:
                z1 = zs * np.tanh(np.arctanh(zc) + rate * s)
                return z1 * sign, big_a - k * z1 * z1
        else:
            s_zero = -z / big_a
            if s < s_zero:
                z1 = z + big_a * s
                return z1 * sign, big_a
        s = s - s_zero
        z = 0.0
    z1 = _loading_flow(z, s, big_a)
    return z1 * sign, big_a * (1.0 - z1 * z1)


@cached_njit
def z_flow1(z0, ds, big_a, gamma_frac):
    """Exact flow for n = 1: loading z = 1 - (1 - z0) exp(-A s); unloading (K = A (1 - 2 g))
    z = (z0 + A/K) exp(K s) - A/K (linear if K = 0) until z crosses zero."""
    if ds == 0.0:
        return z0, big_a * (1.0 - abs(z0))
    sign = 1.0 if ds > 0.0 else -1.0
    s = abs(ds)
    z = z0 * sign
    k = big_a * (1.0 - 2.0 * gamma_frac)
    if z < 0.0:
        if abs(k) > 1e-12 * big_a:
            s_zero = np.log(big_a / (big_a + k * z)) / k
            if s < s_zero:
                z1 = (z + big_a / k) * np.exp(k * s) - big_a / k
                return z1 * sign, big_a + k * z1
        else:
            s_zero = -z / big_a
            if s < s_zero:
                return (z + big_a * s) * sign, big_a
        s = s - s_zero
        z = 0.0
    z1 = 1.0 - (1.0 - min(z, 1.0)) * np.exp(-big_a * s)
    return z1 * sign, big_a * (1.0 - z1)


@cached_njit
def z_step(z0, ds, big_a, gamma_frac, n):
    """z after a displacement increment ds, and dz/ds there: exact for n = 1 and 2, backward Euler otherwise."""
    if n == 2.0:
        return z_flow2(z0, ds, big_a, gamma_frac)
    if n == 1.0:
        return z_flow1(z0, ds, big_a, gamma_frac)
    return z_update(z0, ds, big_a, gamma_frac, n)


@cached_njit
def track_amplitudes(state, x_m, v_m_s):
    """Update the stroke amplitude X (state[6], m) and velocity amplitude V (state[7], m/s) of the last
    completed half-cycle: X = half the travel between the last two displacement extremes, V = the largest
    |v| in that half-cycle. A half-cycle ends when x has retreated REVERSAL_FRACTION x X (at least 1 um)
    from its extreme, so that noise around a reversal does not end it. state[10] direction of travel
    (+-1; +-2 once a previous extreme is known; 0 before any motion), state[11] the extreme of this
    half-cycle so far, state[12] the largest |v| since the last reversal, state[13] the previous extreme."""
    direction = state[10]
    speed = abs(v_m_s)
    sense = 1.0 if direction > 0.0 else -1.0
    if direction == 0.0:
        if x_m != state[11]:
            state[10] = 1.0 if x_m > state[11] else -1.0
            state[11] = x_m
        state[12] = max(state[12], speed)
    elif sense * (x_m - state[11]) >= 0.0:
        state[11] = x_m
        state[12] = max(state[12], speed)
    elif sense * (state[11] - x_m) > max(REVERSAL_FRACTION * state[6], 1e-6):
        if abs(direction) > 1.5:
            state[6] = 0.5 * abs(state[11] - state[13])
            state[7] = state[12]
        else:  # the first stroke from rest: no previous extreme, so X from the centre
            state[6] = max(state[6], abs(state[11]))
            state[7] = max(state[7], state[12])
        state[13] = state[11]
        state[10] = -2.0 * sense
        state[11] = x_m
        state[12] = speed
    else:
        state[12] = max(state[12], speed)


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
