"""numba-compiled force kernels for every model, one step at a time (``step``) or over whole records.

``step(state, coeffs, x_m, v_m_s, u, dt_s) -> force_n`` keeps the state slots every model has
(``identify.model_decl.COMMON_STATE``), applies the input dynamics (``input_dynamics``: lag, then rate
limit) and calls the model's kernel, declared with the model (``identify.model_registry``). The layouts
of ``coeffs`` are in ``identify.kernel_layout`` and ``identify.model_decl``; the hysteretic variable z
in ``identify.kernel_hysteresis`` and spencer-scaled's amplitude tracker in
``identify.kernel_amplitudes``; their public names are importable from here too.
"""

from __future__ import annotations

import numpy as np
from pzdrig.identify.kernel_amplitudes import REVERSAL_FRACTION, TRACK, track_amplitudes
from pzdrig.identify.kernel_hysteresis import z_flow1, z_flow2, z_step, z_update
from pzdrig.identify.kernel_layout import BLOCK, HEADER, MAX_KNOTS, param
from pzdrig.identify.kernel_pzd import PZD_DECL, pzd_force
from pzdrig.identify.model_decl import COMMON_STATE, H, S
from pzdrig.identify.model_registry import ALL_DECLARATIONS, MODEL_IDS, STATE_SIZE, declaration
from pzdrig.identify.models_basic import (
    BINGHAM_DECL,
    BOUC_WEN_DECL,
    TANH_DECL,
    VISCOUS_DECL,
    bingham_force,
    bouc_wen_force,
    tanh_force,
    viscous_force,
)
from pzdrig.identify.models_spencer import (
    SPENCER_DECL,
    SPENCER_SCALED_DECL,
    spencer_force,
    spencer_scaled_force,
)

from pzdrig.numba_cache import cached_njit

__all__ = [
    "BLOCK", "HEADER", "H", "MAX_KNOTS", "MODEL_IDS", "PREFIX_SUBSTEP_FACTOR", "REVERSAL_FRACTION", "S",
    "STATE_SIZE", "TRACK", "input_dynamics", "make_state", "param", "simulate_records", "simulate_window",
    "step", "track_amplitudes", "z_flow1", "z_flow2", "z_step", "z_update",
]

N_COMMON = len(COMMON_STATE)
# INIT_WITH_X[model id, slot]: the slot starts at the first displacement (else 0)
INIT_WITH_X = np.zeros((len(ALL_DECLARATIONS), STATE_SIZE), dtype=np.bool_)
for _d in ALL_DECLARATIONS:
    for _i, _slot in enumerate(_d.state):
        INIT_WITH_X[_d.model_id, N_COMMON + _i] = _slot.init == "x"
# the dispatch in step (ints: compile-time constants)
VISCOUS_ID, BINGHAM_ID, TANH_ID, BOUC_WEN_ID = (d.model_id for d in (VISCOUS_DECL, BINGHAM_DECL, TANH_DECL,
                                                                     BOUC_WEN_DECL))
SPENCER_ID, SPENCER_SCALED_ID = SPENCER_DECL.model_id, SPENCER_SCALED_DECL.model_id
PZD_ID = PZD_DECL.model_id


def make_state(model: str | None = None) -> np.ndarray:
    """A fresh state vector for ``step`` (all zeros: the first call initialises it), sized for
    ``model`` (its declared slots), or for any model when None."""
    return np.zeros(STATE_SIZE if model is None else declaration(model).state_size)


@cached_njit(inline="always")
def input_dynamics(u_eff, u, tau_s, rate_limit, dt_s):
    """The effective input after a step of dt_s: first-order lag tau_s towards u (none if 0), then the
    change limited to rate_limit x dt_s (none if 0). With dt_s = 0 the lag passes u through."""
    target = u
    if tau_s > 0.0 and dt_s > 0.0:
        target = u_eff + (u - u_eff) * (1.0 - np.exp(-dt_s / tau_s))
    if rate_limit > 0.0 and dt_s > 0.0:
        limit = rate_limit * dt_s
        if target > u_eff + limit:
            return u_eff + limit
        if target < u_eff - limit:
            return u_eff - limit
    return target


@cached_njit
def step(state, coeffs, x_m, v_m_s, u, dt_s):
    """Advance the model by dt_s to the new sample (x_m, v_m_s, u) and return the force (N).

    The first call on a fresh state only initialises it (no history) and returns the force there.
    """
    model = int(coeffs[H.MODEL_ID])
    if state[S.INITIALISED] == 0.0:
        state[S.INITIALISED] = 1.0
        state[S.X_PREV] = x_m
        state[S.V_PREV] = v_m_s
        state[S.U_EFF] = u
        for k in range(N_COMMON, min(len(state), STATE_SIZE)):
            state[k] = x_m if INIT_WITH_X[model, k] else 0.0
        dt_s = 0.0
    x0 = state[S.X_PREV]
    v0 = state[S.V_PREV]
    u_eff = input_dynamics(state[S.U_EFF], u, coeffs[H.INPUT_LAG_S], coeffs[H.INPUT_RATE_LIMIT_PER_S], dt_s)
    if model == VISCOUS_ID:
        force = viscous_force(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s)
    elif model == BINGHAM_ID:
        force = bingham_force(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s)
    elif model == TANH_ID:
        force = tanh_force(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s)
    elif model == BOUC_WEN_ID:
        force = bouc_wen_force(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s)
    elif model == SPENCER_ID:
        force = spencer_force(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s)
    elif model == SPENCER_SCALED_ID:
        force = spencer_scaled_force(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s)
    elif model == PZD_ID:
        force = pzd_force(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s)
    else:
        force = np.nan
    state[S.X_PREV] = x_m
    state[S.V_PREV] = v_m_s
    state[S.U_EFF] = u_eff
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
    coarse[H.SUBSTEP_CRITERION] *= PREFIX_SUBSTEP_FACTOR
    state = np.zeros(STATE_SIZE)
    for i in range(len(time_s)):
        dt = time_s[i] - time_s[i - 1] if i > 0 else 0.0
        out[i] = step(state, coarse if i < n_prefix else coeffs, x_m[i], v_m_s[i], u[i], dt)
    return out
