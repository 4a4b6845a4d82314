"""The half-car plate's compiled step kernels, shared by every closed loop (``simulate``,
``loop_model``, ``loop_sim_pzd``): geometry, leg sensing, RK4 advance and the record row.

State x = [z (m), phi (rad), z_dot (m/s), phi_dot (rad/s)]; parameter vector p =
``HalfCarParams.as_array()`` = [m, I_y, k1, k2, x_1, x_2, x_k] (SI). Legs along the last axis.
"""

from __future__ import annotations

import numpy as np

from pzdrig.numba_cache import cached_njit

#: columns of one record row: t, z, phi, a_K, S[2], T[2], V[2], travel[2], c_cmd[2], u[2]
N_COLUMNS = 16


@cached_njit
def _deriv(x, zeta, tf, p, out):
    m, inertia, k1, k2, x1, x2 = p[0], p[1], p[2], p[3], p[4], p[5]
    f1 = k1 * (zeta[0] - x[0] - x1 * x[1]) + tf[0]
    f2 = k2 * (zeta[1] - x[0] - x2 * x[1]) + tf[1]
    out[0] = x[2]
    out[1] = x[3]
    out[2] = (f1 + f2) / m
    out[3] = (x1 * f1 + x2 * f2) / inertia


@cached_njit
def plate_geometry(p):
    """Leg positions x_i (m), the D vector D_i = 1/m + x_k x_i / I_y and the spring rates k_i (N/m) from p."""
    xs = np.array([p[4], p[5]])
    return xs, 1.0 / p[0] + p[6] * xs / p[1], np.array([p[2], p[3]])


@cached_njit
def sense_legs(x, xs, kk, zeta, zeta_dot, r, v, s, body_v, road_v):
    """Per leg from the state x and the road: travel r = zeta - y (m), rate v (m/s), spring force s (N),
    body velocity body_v and road velocity road_v (m/s); written into the given arrays."""
    for i in range(2):
        y = x[0] + xs[i] * x[1]
        yd = x[2] + xs[i] * x[3]
        r[i] = zeta[i] - y
        v[i] = zeta_dot[i] - yd
        s[i] = kk[i] * r[i]
        body_v[i] = yd
        road_v[i] = zeta_dot[i]


@cached_njit
def record_step(o, t, x, d, s, tf, v, r, c_cmd, u):
    """Fill one record row o (``N_COLUMNS``) at time t (s); a_K = D . (S + T)."""
    o[0] = t
    o[1] = x[0]
    o[2] = x[1]
    o[3] = d[0] * (s[0] + tf[0]) + d[1] * (s[1] + tf[1])
    for i in range(2):
        o[4 + i] = s[i]
        o[6 + i] = tf[i]
        o[8 + i] = v[i]
        o[10 + i] = r[i]
        o[12 + i] = c_cmd[i]
        o[14 + i] = u[i]


@cached_njit
def rk4_step(x, z0, z1, z2, tf, p, dt, k):
    """One RK4 step with leg forces tf held, road at t (z0), t + dt/2 (z1), t + dt (z2); k: (5, 4) scratch."""
    xt = k[4]
    _deriv(x, z0, tf, p, k[0])
    for q in range(4):
        xt[q] = x[q] + 0.5 * dt * k[0, q]
    _deriv(xt, z1, tf, p, k[1])
    for q in range(4):
        xt[q] = x[q] + 0.5 * dt * k[1, q]
    _deriv(xt, z1, tf, p, k[2])
    for q in range(4):
        xt[q] = x[q] + dt * k[2, q]
    _deriv(xt, z2, tf, p, k[3])
    for q in range(4):
        x[q] += dt / 6.0 * (k[0, q] + 2.0 * k[1, q] + 2.0 * k[2, q] + k[3, q])
