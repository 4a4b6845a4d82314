"""The causal stroke and velocity amplitude tracker of spencer-scaled (numba kernel, state in place).

Its state slots (``TRACKER_SLOTS``) are a group inside a model's state declaration; the kernel gets the
index of the group's first slot and reads the others through the offsets ``TRACK``.
"""

from __future__ import annotations

from pzdrig.identify.model_decl import StateSlot, slot_offsets

from pzdrig.numba_cache import cached_njit

REVERSAL_FRACTION = 0.02  # a half-cycle ends once x retreats 2 % of the stroke amplitude from its extreme

TRACKER_SLOTS = (
    StateSlot("amp_x", "zero", "stroke amplitude X of the last half-cycle (m)"),
    StateSlot("amp_v", "zero", "velocity amplitude V of the last half-cycle (m/s)"),
    StateSlot("direction", "zero", "direction of travel +-1 (+-2 once a previous extreme is known; 0 at rest)"),
    StateSlot("x_extreme", "x", "extreme of this half-cycle so far (m)"),
    StateSlot("v_max", "zero", "largest |v| since the last reversal (m/s)"),
    StateSlot("x_extreme_prev", "zero", "previous extreme (m)"),
)
TRACK = slot_offsets("Tracker", TRACKER_SLOTS)


@cached_njit
def track_amplitudes(state, base, x_m, v_m_s):
    """Update the stroke amplitude X (m) and velocity amplitude V (m/s) of the last completed
    half-cycle, in the ``TRACKER_SLOTS`` group that starts at ``state[base]``: X = half the travel
    between the last two displacement extremes, V = the largest |v| in that half-cycle. A half-cycle
    ends when x has retreated REVERSAL_FRACTION x X (at least 1 um) from its extreme, so that noise
    around a reversal does not end it."""
    amp_x = base + TRACK.AMP_X
    amp_v = base + TRACK.AMP_V
    dirn = base + TRACK.DIRECTION
    ext = base + TRACK.X_EXTREME
    vmax = base + TRACK.V_MAX
    ext_prev = base + TRACK.X_EXTREME_PREV
    direction = state[dirn]
    speed = abs(v_m_s)
    sense = 1.0 if direction > 0.0 else -1.0
    if direction == 0.0:
        if x_m != state[ext]:
            state[dirn] = 1.0 if x_m > state[ext] else -1.0
            state[ext] = x_m
        state[vmax] = max(state[vmax], speed)
    elif sense * (x_m - state[ext]) >= 0.0:
        state[ext] = x_m
        state[vmax] = max(state[vmax], speed)
    elif sense * (state[ext] - x_m) > max(REVERSAL_FRACTION * state[amp_x], 1e-6):
        if abs(direction) > 1.5:
            state[amp_x] = 0.5 * abs(state[ext] - state[ext_prev])
            state[amp_v] = state[vmax]
        else:  # the first stroke from rest: no previous extreme, so X from the centre
            state[amp_x] = max(state[amp_x], abs(state[ext]))
            state[amp_v] = max(state[amp_v], state[vmax])
        state[ext_prev] = state[ext]
        state[dirn] = -2.0 * sense
        state[ext] = x_m
        state[vmax] = speed
    else:
        state[vmax] = max(state[vmax], speed)
