"""Reference controller model of the *simulated* PZD, in the ``identify`` export's form.

It is what a perfect equivalent-viscous identification of ``rig.sim`` would give: c(U) from the
simulator's noise-free ``equivalent_damping_true`` (1 Hz, 22 mm, 40 degC) at 8 voltage knots,
piecewise linear in U, F = c(U_eff) v, U_eff a first-order lag of the command (the stack's 3 ms).
It runs through ``identify.kernels.step`` (viscous model, id 0), so it exercises the same kernel
path as an identified export. Use it as the yardstick next to an identified model; it is not one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Voltage knots (V), denser where c(U) is steep.
KNOTS_V = (-20.0, 20.0, 50.0, 80.0, 100.0, 120.0, 135.0, 150.0)


@dataclass
class ReferenceViscousModel:
    """ControllerModel-like object (attributes as in identify/README.md)."""

    knots_v: np.ndarray
    damping_n_s_m: np.ndarray
    input_lag_s: float = 0.003
    coeffs: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        from pzdrig.identify.kernels import BLOCK, HEADER, MAX_KNOTS, MODEL_IDS

        if np.any(np.diff(self.damping_n_s_m) <= 0) or np.any(np.diff(self.knots_v) <= 0):
            raise ValueError("reference model: knots and damping values must be strictly increasing")
        n = self.knots_v.size
        if n > MAX_KNOTS:
            raise ValueError(f"reference model: {n} knots exceed identify's MAX_KNOTS={MAX_KNOTS}")
        c = np.zeros(HEADER + 2 * BLOCK)
        c[0], c[1], c[2], c[3], c[4] = MODEL_IDS["viscous"], 2, self.input_lag_s, 1.0, 1
        b = HEADER  # parameter 0: damping, piecewise linear in U
        c[b], c[b + 1] = 2, n
        c[b + 2 : b + 2 + n] = self.knots_v
        c[b + 2 + MAX_KNOTS : b + 2 + MAX_KNOTS + n] = self.damping_n_s_m
        b = HEADER + BLOCK  # parameter 1: force offset, constant 0
        c[b], c[b + 1] = 0, 1
        self.coeffs = c

    @property
    def c_min(self) -> float:
        return float(self.damping_n_s_m[0])

    @property
    def c_max(self) -> float:
        return float(self.damping_n_s_m[-1])

    @property
    def u_at_c_min(self) -> float:
        return float(self.knots_v[0])

    @property
    def u_at_c_max(self) -> float:
        return float(self.knots_v[-1])

    def input_for_damping(self, c: float) -> float:
        """Stack voltage (V) giving damping c (N s/m); c clamped to [c_min, c_max]."""
        return float(np.interp(c, self.damping_n_s_m, self.knots_v))

    def make_state(self) -> np.ndarray:
        from pzdrig.identify.kernels import make_state

        return make_state()


def sim_pzd_reference_model(input_lag_s: float = 0.003) -> ReferenceViscousModel:
    """Build the reference model from ``rig.sim.damper.equivalent_damping_true`` (about 0.3 s)."""
    from pzdrig.rig.sim.damper import equivalent_damping_true

    knots = np.array(KNOTS_V)
    c = np.array([equivalent_damping_true(float(u), 0.022, 1.0, 40.0) for u in knots])
    return ReferenceViscousModel(knots, c, input_lag_s)
