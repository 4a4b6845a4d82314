"""Declarations and the kernel of the Spencer (1997) model and of spencer-scaled.

spencer-scaled's parameters start with spencer's, in the same order (checked at import), so one kernel
reads both through ``SPENCER.*`` and spencer-scaled's own through ``SPENCER_SCALED.*``.
"""

from __future__ import annotations

import numpy as np
from pzdrig.identify.kernel_amplitudes import TRACK, TRACKER_SLOTS, track_amplitudes
from pzdrig.identify.kernel_hysteresis import z_step
from pzdrig.identify.kernel_layout import param
from pzdrig.identify.model_decl import H, ModelDecl, ParamDecl, StateSlot, param_slots, state_slots
from pzdrig.identify.models_basic import damping_param, f0_param, hysteresis_params

from pzdrig.numba_cache import cached_njit


def spencer_params(n_fixed: float) -> tuple[ParamDecl, ...]:
    return (
        ParamDecl("alpha", "N", (0.0, "1"), (3, "f"), (0.5, "f"), False, "hysteretic force scale", varies=True),
        damping_param("c0", 0.3, "high-velocity damping"),
        ParamDecl("k0", "N/m", (0.0, "1"), (2, "k_ref"), (0.01, "k_ref"), False, "stiffness in the y branch"),
        ParamDecl("c1", "N*s/m", (1e-2, "c_ref"), (1e3, "c_ref"), (10, "c_ref"), True,
                  "low-velocity roll-off damping", varies=True),
        ParamDecl("k1", "N/m", (0.0, "1"), (2, "k_ref"), (0.01, "k_ref"), False, "accumulator stiffness (>= 0)"),
        *hysteresis_params(n_fixed),
        f0_param(),
    )


SPENCER_PARAMS = spencer_params(1.0)
SPENCER = param_slots("Spencer", SPENCER_PARAMS)
SPENCER_STATE_SLOTS = (StateSlot("y", "x", "internal displacement y of the Spencer model (m)"),
                       StateSlot("z", "zero", "hysteretic variable z (|z| <= 1)"))
SPENCER_STATE = state_slots("SpencerState", SPENCER_STATE_SLOTS)

SPENCER_SCALED_PARAMS = (
    *spencer_params(2.0),
    ParamDecl("p_c1", "1", (0.0, "1"), (2.0, "1"), (1.0, "1"), False, "exponent: c1 ~ (v_ref / V)^p_c1"),
    ParamDecl("q_A", "1", (0.0, "1"), (2.0, "1"), (0.0, "1"), False, "exponent: A ~ (x_ref / X)^q_A", fixed=1.0),
    ParamDecl("v_ref", "m/s", (1e-3, "v"), (10, "v"), (1.0, "v"), True, "reference velocity amplitude"),
    ParamDecl("x_ref", "m", (1e-3, "x"), (10, "x"), (1.0, "x"), True, "reference stroke amplitude"),
    ParamDecl("p_alpha", "1", (-1.0, "1"), (1.0, "1"), (0.0, "1"), False, "exponent: alpha ~ (v_ref / V)^p_alpha"),
    ParamDecl("p_c0", "1", (-1.0, "1"), (2.0, "1"), (0.0, "1"), False, "exponent: c0 ~ (v_ref / V)^p_c0",
              fixed=1.0),
    ParamDecl("q_k", "1", (0.0, "1"), (2.0, "1"), (0.0, "1"), False, "exponent: k0, k1 ~ (x_ref / X)^q_k",
              fixed=0.0),
    ParamDecl("tau_f", "s", (0.0, "1"), (0.05, "1"), (0.002, "1"), False, "force lag time constant (first order)",
              varies=True),
    ParamDecl("kappa_x", "1/m", (-0.5, "1/x"), (0.5, "1/x"), (0.0, "1"), False,
              "force tilt along the stroke: force x (1 - (kappa_x + kappa_z z) x)"),
    ParamDecl("kappa_z", "1/m", (-0.5, "1/x"), (0.5, "1/x"), (0.0, "1"), False,
              "branch-dependent part of the tilt (z = +1 rising, -1 falling branch)"),
    ParamDecl("q_kappa", "1", (0.0, "1"), (1.0, "1"), (0.0, "1"), False,
              "exponent: tilt ~ (x_ref / X)^q_kappa (1: the tilt scales with the stroke)", fixed=0.0),
    ParamDecl("a_dir", "1", (-0.8, "1"), (0.8, "1"), (0.0, "1"), False,
              "direction asymmetry of A: A (1 + a_dir) rising, A (1 - a_dir) falling stroke"),
    ParamDecl("m_eff", "kg", (-2, "m_ref"), (2, "m_ref"), (0.0, "1"), False,
              "effective mass (fluid in the bypass, moving parts): m_eff dv/dt", fixed=0.0),
)
SPENCER_SCALED = param_slots("SpencerScaled", SPENCER_SCALED_PARAMS)
SPENCER_SCALED_STATE_SLOTS = (
    *SPENCER_STATE_SLOTS,
    StateSlot("f_lag", "zero", "lagged force of the previous step (N)"),
    StateSlot("f_raw", "zero", "unlagged force of the previous step (N)"),
    *TRACKER_SLOTS,
)
SPENCER_SCALED_STATE = state_slots("SpencerScaledState", SPENCER_SCALED_STATE_SLOTS)

if ([p.name for p in SPENCER_SCALED_PARAMS[:len(SPENCER_PARAMS)]] != [p.name for p in SPENCER_PARAMS]
        or SPENCER_SCALED_STATE[:len(SPENCER_STATE)] != SPENCER_STATE):
    raise RuntimeError("spencer-scaled must start with spencer's parameters and state slots (one kernel)")


@cached_njit
def spencer_family(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s, scaled):
    """Spencer's force; with ``scaled`` the spencer-scaled extensions (see identify/models.py)."""
    dx = x_m - x0
    y = state[SPENCER_STATE.Y]
    z = state[SPENCER_STATE.Z]
    alpha = param(coeffs, SPENCER.ALPHA, u_eff)
    c0 = param(coeffs, SPENCER.C0, u_eff)
    k0 = param(coeffs, SPENCER.K0, u_eff)
    c1 = param(coeffs, SPENCER.C1, u_eff)
    k1 = param(coeffs, SPENCER.K1, u_eff)
    big_a = param(coeffs, SPENCER.A, u_eff)
    gfrac = param(coeffs, SPENCER.GAMMA_FRAC, u_eff)
    n = param(coeffs, SPENCER.N, u_eff)
    f0 = param(coeffs, SPENCER.F0, u_eff)
    if scaled:
        # parameters scale with the running stroke amplitude X and velocity amplitude V of the last
        # half-cycle (see track_amplitudes); the current |x|, |v| cover the first stroke
        track = SPENCER_SCALED_STATE.AMP_X
        track_amplitudes(state, track, x_m, v_m_s)
        amp = max(state[track + TRACK.AMP_X], abs(x_m), 1e-9)
        v_amp = max(state[track + TRACK.AMP_V], abs(v_m_s), 1e-9)
        v_rel = param(coeffs, SPENCER_SCALED.V_REF, u_eff) / v_amp
        c_unscaled = c0 + c1
        c1 *= v_rel ** param(coeffs, SPENCER_SCALED.P_C1, u_eff)
        c0 *= v_rel ** param(coeffs, SPENCER_SCALED.P_C0, u_eff)
        x_rel = param(coeffs, SPENCER_SCALED.X_REF, u_eff) / amp
        # direction-dependent pre-yield slope (the two chambers differ): A (1 + a_dir d), d = +-1 the
        # direction of travel from the tracker (robust to velocity noise around a reversal)
        travel = state[track + TRACK.DIRECTION]
        a_dir_scale = 1.0
        if travel != 0.0:
            a_dir_scale = 1.0 + param(coeffs, SPENCER_SCALED.A_DIR, u_eff) * (1.0 if travel > 0.0 else -1.0)
        p_alpha = param(coeffs, SPENCER_SCALED.P_ALPHA, u_eff)
        q_a = param(coeffs, SPENCER_SCALED.Q_A, u_eff)
        alpha_a_scale = v_rel ** p_alpha * x_rel ** q_a * a_dir_scale
        alpha *= v_rel ** p_alpha
        big_a *= x_rel ** q_a * a_dir_scale
        k_scale = x_rel ** param(coeffs, SPENCER_SCALED.Q_K, u_eff)
        k0 *= k_scale
        k1 *= k_scale
        # a frozen rate (fitting) is for X = x_ref, V = v_ref: scale it to this motion
        rate_scale = max(alpha_a_scale, k_scale) * c_unscaled / (c0 + c1)
    else:
        rate_scale = 1.0
        x_rel = 1.0
    csum = c0 + c1
    # sub-steps keep h * (k0 + alpha A) / (c0 + c1) (the y-branch rate) below the criterion
    frozen = coeffs[H.FROZEN_RATE]
    criterion = coeffs[H.SUBSTEP_CRITERION]
    max_sub = int(coeffs[H.MAX_SUBSTEPS])
    rate = frozen * rate_scale if frozen > 0.0 else (k0 + alpha * big_a) / csum
    nsub = min(1 + int(dt_s * rate / criterion), max_sub)
    if n != 2.0 and n != 1.0:
        nsub = min(max(nsub, 1 + int(abs(dx) * big_a / criterion)), max_sub)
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
    if scaled:
        # position-dependent force scale along the stroke, different on the two branches (z = +-1):
        # c1 ydot (1 - (kappa_x + kappa_z z) x (x_ref / X)^q_kappa)
        tilt = (param(coeffs, SPENCER_SCALED.KAPPA_X, u_eff) + param(coeffs, SPENCER_SCALED.KAPPA_Z, u_eff) * z) * x_m
        force -= c1 * ydot * tilt * x_rel ** param(coeffs, SPENCER_SCALED.Q_KAPPA, u_eff)
        # force lag (first order, time constant tau_f(u)): exact for a force linear over the step
        raw = force
        tau_f = param(coeffs, SPENCER_SCALED.TAU_F, u_eff)
        f_lag = state[SPENCER_SCALED_STATE.F_LAG]
        f_raw = state[SPENCER_SCALED_STATE.F_RAW]
        if tau_f > 0.0 and dt_s > 0.0:
            e = np.exp(-dt_s / tau_f)
            force = e * f_lag + (1.0 - e) * f_raw + (raw - f_raw) * (1.0 - tau_f / dt_s * (1.0 - e))
        state[SPENCER_SCALED_STATE.F_LAG] = force
        state[SPENCER_SCALED_STATE.F_RAW] = raw
        # inertia of the fluid and moving parts: m_eff dv/dt (finite difference over the step)
        if dt_s > 0.0:
            force += param(coeffs, SPENCER_SCALED.M_EFF, u_eff) * (v_m_s - v0) / dt_s
    state[SPENCER_STATE.Y] = y
    state[SPENCER_STATE.Z] = z
    return force


@cached_njit
def spencer_force(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s):
    return spencer_family(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s, False)


@cached_njit
def spencer_scaled_force(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s):
    return spencer_family(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s, True)


SPENCER_DECL = ModelDecl(
    "spencer", 4, SPENCER_PARAMS, SPENCER_STATE_SLOTS, spencer_force,
    "c1 y' + k1 x + f0, y' = (alpha z + c0 v + k0 (x - y))/(c0 + c1), z driven by x - y")
SPENCER_SCALED_DECL = ModelDecl(
    "spencer-scaled", 5, SPENCER_SCALED_PARAMS, SPENCER_SCALED_STATE_SLOTS, spencer_scaled_force,
    "spencer with A (x_ref/X)^q_A (1 + a_dir d), c1 (v_ref/V)^p_c1, c0 (v_ref/V)^p_c0, alpha (v_ref/V)^p_alpha, "
    "k0, k1 (x_ref/X)^q_k; c1 y' tilted by (1 - (kappa_x + kappa_z z) x (x_ref/X)^q_kappa); force through a "
    "first-order lag tau_f(u); + m_eff dv/dt",
    conventions={"x_ref": 0.01, "v_ref": 0.1})
