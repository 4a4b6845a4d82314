"""The force kernels' coefficient vector and state vector layouts, and ``param``: a base parameter's
value at a control input (numba, inlined into the kernels).

The coefficient vector ``coeffs`` (float64) holds the model and its input-dependent parameters:

    coeffs[0] model id (``MODEL_IDS``: 0 viscous, 1 bingham, 2 tanh, 3 bouc-wen, 4 spencer, 5 spencer-scaled)
    coeffs[1] number of base parameters P
    coeffs[2] input lag time constant tau_s (0 = no lag): du_eff/dt = (u - u_eff) / tau_s
    coeffs[3] sub-step criterion: spencer: max h (k0 + alpha A) / (c0 + c1) per sub-step;
              for n != 2 also max |A ds| per sub-step (n = 1, 2 use the exact z flow)
    coeffs[4] max sub-steps per call
    coeffs[5] if > 0: the rate (spencer, 1/s) or A (bouc-wen, 1/m) used for the sub-step count
              instead of the parameter values (keeps residuals smooth while fitting)
    coeffs[HEADER + BLOCK*i : HEADER + BLOCK*(i+1)] (HEADER = 8, BLOCK = 18) base parameter i:
        [kind, n, knots[MAX_KNOTS], values[MAX_KNOTS]] (MAX_KNOTS = 8)  kind 0 constant (values[0]),
        1 polynomial in u (values = c0, c1, c2), 2 piecewise-linear over knots (clamped outside)

The state vector (``make_state()``, float64[STATE_SIZE = 14]): [initialised, x_prev, v_prev, u_eff, y, z, X, V,
F_lag, F_raw, direction, x_extreme, v_max, x_extreme_prev] (spencer-scaled only from X on: X, V the stroke
and velocity amplitude of the last half-cycle (``identify.kernel_amplitudes.track_amplitudes``); F_lag,
F_raw the lagged and the unlagged force of the previous step).
"""

from __future__ import annotations

import numpy as np

from pzdrig.numba_cache import cached_njit

HEADER = 8
BLOCK = 18
MAX_KNOTS = 8
STATE_SIZE = 14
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

