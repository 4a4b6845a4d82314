"""Declarations and kernels of the viscous, Bingham, tanh and Bouc-Wen models.

Each kernel reads its parameters through the constants made from its declaration (``VISCOUS.C``, ...)
and its state through ``BOUC_WEN_STATE.Z``; signature as in ``identify.model_decl.ModelDecl``.
"""

from __future__ import annotations

import numpy as np
from pzdrig.identify.kernel_hysteresis import z_step
from pzdrig.identify.kernel_layout import param
from pzdrig.identify.model_decl import H, ModelDecl, ParamDecl, StateSlot, param_slots, state_slots

from pzdrig.numba_cache import cached_njit


def f0_param() -> ParamDecl:
    return ParamDecl("f0", "N", (-0.3, "f"), (0.3, "f"), (0.0, "1"), False, "force offset", varies=True)


def damping_param(name: str, default: float, description: str, varies: bool = True) -> ParamDecl:
    return ParamDecl(name, "N*s/m", (1e-3, "c_ref"), (20, "c_ref"), (default, "c_ref"), True, description,
                     varies=varies)


def hysteresis_params(n_fixed: float) -> tuple[ParamDecl, ...]:
    """A, gamma_frac and n of the normalised Bouc-Wen variable z (n fixed at ``n_fixed`` by default)."""
    return (ParamDecl("A", "1/m", (1.0, "1/x"), (1e4, "1/x"), (100.0, "1/x"), True,
                      "pre-yield slope of z (1/yield disp.)"),
            ParamDecl("gamma_frac", "1", (0.0, "1"), (10.0, "1"), (0.5, "1"), False, "gamma/(beta+gamma)"),
            ParamDecl("n", "1", (1.0, "1"), (4.0, "1"), (2.0, "1"), False, "Bouc-Wen exponent", fixed=n_fixed))


# --- viscous --------------------------------------------------------------------------------------
VISCOUS_PARAMS = (damping_param("c", 1.0, "viscous damping"), f0_param())
VISCOUS = param_slots("Viscous", VISCOUS_PARAMS)


@cached_njit
def viscous_force(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s):
    return param(coeffs, VISCOUS.C, u_eff) * v_m_s + param(coeffs, VISCOUS.F0, u_eff)


VISCOUS_DECL = ModelDecl("viscous", 0, VISCOUS_PARAMS, (), viscous_force, "c v + f0")

# --- bingham --------------------------------------------------------------------------------------
BINGHAM_PARAMS = (
    ParamDecl("fc", "N", (0.0, "1"), (2, "f"), (0.5, "f"), False, "yield (friction) force", varies=True),
    damping_param("c0", 0.5, "post-yield damping"),
    f0_param(),
)
BINGHAM = param_slots("Bingham", BINGHAM_PARAMS)


@cached_njit
def bingham_force(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s):
    sgn = 1.0 if v_m_s > 0.0 else (-1.0 if v_m_s < 0.0 else 0.0)
    return (param(coeffs, BINGHAM.FC, u_eff) * sgn + param(coeffs, BINGHAM.C0, u_eff) * v_m_s
            + param(coeffs, BINGHAM.F0, u_eff))


BINGHAM_DECL = ModelDecl("bingham", 1, BINGHAM_PARAMS, (), bingham_force, "fc sgn(v) + c0 v + f0")

# --- tanh (Kwok et al. 2006) ----------------------------------------------------------------------
TANH_PARAMS = (
    damping_param("c", 0.3, "viscous damping"),
    ParamDecl("k", "N/m", (-2, "k_ref"), (2, "k_ref"), (0.0, "1"), False, "stiffness", varies=True),
    ParamDecl("alpha", "N", (0.0, "1"), (2, "f"), (0.5, "f"), False, "hysteretic force scale", varies=True),
    ParamDecl("beta", "s/m", (0.3, "1/v"), (3e3, "1/v"), (30, "1/v"), True, "velocity scale of tanh"),
    ParamDecl("delta", "1", (-3.0, "1"), (3.0, "1"), (0.0, "1"), False, "displacement-sign shift of tanh"),
    f0_param(),
)
TANH = param_slots("Tanh", TANH_PARAMS)


@cached_njit
def tanh_force(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s):
    sgn = 1.0 if x_m > 0.0 else (-1.0 if x_m < 0.0 else 0.0)
    return (param(coeffs, TANH.C, u_eff) * v_m_s + param(coeffs, TANH.K, u_eff) * x_m
            + param(coeffs, TANH.ALPHA, u_eff) * np.tanh(param(coeffs, TANH.BETA, u_eff) * v_m_s
                                                         + param(coeffs, TANH.DELTA, u_eff) * sgn)
            + param(coeffs, TANH.F0, u_eff))


TANH_DECL = ModelDecl("tanh", 2, TANH_PARAMS, (), tanh_force,
                      "c v + k x + alpha tanh(beta v + delta sgn(x)) + f0")

# --- bouc-wen -------------------------------------------------------------------------------------
BOUC_WEN_PARAMS = (
    damping_param("c0", 0.3, "viscous damping"),
    ParamDecl("k0", "N/m", (0.0, "1"), (2, "k_ref"), (0.01, "k_ref"), False,
              "stiffness (>= 0: a negative one destabilises the closed loop)", varies=True),
    ParamDecl("alpha", "N", (0.0, "1"), (2, "f"), (0.5, "f"), False, "hysteretic force scale", varies=True),
    *hysteresis_params(1.0),
    f0_param(),
)
BOUC_WEN = param_slots("BoucWen", BOUC_WEN_PARAMS)
BOUC_WEN_STATE_SLOTS = (StateSlot("z", "zero", "hysteretic variable z (|z| <= 1)"),)
BOUC_WEN_STATE = state_slots("BoucWenState", BOUC_WEN_STATE_SLOTS)


@cached_njit
def bouc_wen_force(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s):
    dx = x_m - x0
    z = state[BOUC_WEN_STATE.Z]
    big_a = param(coeffs, BOUC_WEN.A, u_eff)
    gfrac = param(coeffs, BOUC_WEN.GAMMA_FRAC, u_eff)
    n = param(coeffs, BOUC_WEN.N, u_eff)
    nsub = 1
    if n != 2.0 and n != 1.0:
        ref = coeffs[H.FROZEN_RATE] if coeffs[H.FROZEN_RATE] > 0.0 else big_a
        nsub = min(1 + int(abs(dx) * ref / coeffs[H.SUBSTEP_CRITERION]), int(coeffs[H.MAX_SUBSTEPS]))
    for _j in range(nsub):
        z, _dz = z_step(z, dx / nsub, big_a, gfrac, n)
    state[BOUC_WEN_STATE.Z] = z
    return (param(coeffs, BOUC_WEN.C0, u_eff) * v_m_s + param(coeffs, BOUC_WEN.K0, u_eff) * x_m
            + param(coeffs, BOUC_WEN.ALPHA, u_eff) * z + param(coeffs, BOUC_WEN.F0, u_eff))


BOUC_WEN_DECL = ModelDecl("bouc-wen", 3, BOUC_WEN_PARAMS, BOUC_WEN_STATE_SLOTS, bouc_wen_force,
                          "c0 v + k0 x + alpha z + f0, dz/dx = A (1 - (1 - g + g sgn(v z)) |z|^n)")
