"""The causal stroke and velocity amplitude tracker of spencer-scaled (numba kernel, state in place)."""

from __future__ import annotations

from pzdrig.numba_cache import cached_njit

REVERSAL_FRACTION = 0.02  # a half-cycle ends once x retreats 2 % of the stroke amplitude from its extreme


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

