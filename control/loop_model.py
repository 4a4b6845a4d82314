"""The closed loop with an identified damper model in it (``identify.kernels.step``), numba-cached.

Kept apart from ``control.simulate`` so that ``control`` imports without ``identify``; the kernel is
called as a global (not passed as a first-class function) so the compiled loop can be cached.
"""

from __future__ import annotations

import numpy as np
from pzdrig.control.laws import requested_damping
from pzdrig.control.plate import N_COLUMNS, plate_geometry, record_step, rk4_step, sense_legs
from pzdrig.identify.kernels import step as identify_step

from pzdrig.numba_cache import cached_njit


@cached_njit(nogil=True)  # a whole run: other threads (a service's CAN reader) keep running
def run_loop_model(
    dt,
    zeta_h,
    zeta_dot_h,
    p,
    law,
    lp,
    c_min,
    c_max,
    kparams,
    kstate0,
    c_grid,
    u_grid,
    lag_s,
    lag_in_kernel,
):
    """Closed loop with an ``identify`` model (``identify.kernels.step``); same record as ``run_loop_ideal``."""
    n_steps = (zeta_h.shape[0] - 1) // 2
    xs, d, kk = plate_geometry(p)
    x = np.zeros(4)
    out = np.empty((n_steps, N_COLUMNS))
    buf = np.empty((8, 2))
    r, v, s, body_v, road_v, c_cmd, tf, u_eff = buf[0], buf[1], buf[2], buf[3], buf[4], buf[5], buf[6], buf[7]
    work = np.zeros((4, 2))
    scratch = np.empty((5, 4))
    kstate = np.empty((2, kstate0.size))
    f_rest = np.empty(2)
    for i in range(2):
        u_eff[i] = np.interp(c_min, c_grid, u_grid)
        # force at rest at the initial input (e.g. the accumulator's gas force f0): carried by the
        # static equilibrium, like the spring preload, so it is not applied as a step at t = 0
        kstate[i, :] = kstate0
        f_rest[i] = identify_step(kstate[i], kparams, 0.0, 0.0, u_eff[i], dt)
        kstate[i, :] = kstate0
    a_lag = 1.0 - np.exp(-dt / lag_s) if lag_s > 0.0 else 1.0
    for n in range(n_steps):
        j = 2 * n
        sense_legs(x, xs, kk, zeta_h[j], zeta_dot_h[j], r, v, s, body_v, road_v)
        requested_damping(law, lp, c_min, c_max, v, s, d, body_v, road_v, work, c_cmd)
        for i in range(2):
            u_cmd = np.interp(c_cmd[i], c_grid, u_grid)
            if lag_in_kernel:
                u_eff[i] = u_cmd
            else:
                u_eff[i] += a_lag * (u_cmd - u_eff[i])
            tf[i] = f_rest[i] - identify_step(kstate[i], kparams, -r[i], -v[i], u_eff[i], dt)
        record_step(out[n], n * dt, x, d, s, tf, v, r, c_cmd, u_eff)
        rk4_step(x, zeta_h[j], zeta_h[j + 1], zeta_h[j + 2], tf, p, dt, scratch)
    return out

