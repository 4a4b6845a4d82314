"""The damper model family behind one interface.

Every model has named base parameters (``ParamSpec``: unit, bounds, default, log scaling) and each
base parameter depends on the control input u in one of four ways (``DEPENDENCE_KINDS``):

- ``constant``: one value;
- ``linear``: values at the lowest and highest level (named ``alpha[u=0]``, ``alpha[u=1]``);
- ``quadratic``: values at the lowest, middle and highest level;
- ``piecewise``: one value at each tested level, linear in between, clamped outside.

Fit parameters are these knot values, so each has the physical bounds of its base parameter.
``DamperModel.simulate(t, x, v, u)`` runs the numba kernel (``identify.kernels``).

Models (SI; z is the normalised hysteretic variable, |z| <= 1, with Spencer's beta = (1-g) A,
gamma = g A, so that beta + gamma = A):

- viscous:  F = c v + f0
- bingham:  F = fc sgn(v) + c0 v + f0
- tanh (Kwok et al. 2006): F = c v + k x + alpha tanh(beta v + delta sgn(x)) + f0
- bouc-wen: F = c0 v + k0 x + alpha z + f0,  dz/dx = A (1 - (1 - g + g sgn(v z)) |z|^n)
- spencer (Spencer et al. 1997): F = c1 dy/dt + k1 x + f0,
  dy/dt = (alpha z + c0 v + k0 (x - y)) / (c0 + c1),  dz/d(x-y) as for bouc-wen,
  with a first-order lag tau on the control input.
- spencer-scaled: spencer whose parameters scale with the running stroke X and velocity amplitude V
  (amplitude/frequency-dependent parameters as in e.g. Qian et al. 2024, Actuators 13:297):
  A (x_ref/X)^q_A (1 + a_dir d), c1 (v_ref/V)^p_c1, c0 (v_ref/V)^p_c0, alpha (v_ref/V)^p_alpha,
  k0, k1 (x_ref/X)^q_k, with d = +-1 the direction of travel; the hysteretic force c1 dy/dt is tilted
  along the stroke by (1 - (kappa_x + kappa_z z) x (x_ref/X)^q_kappa) (the force level changes along
  the stroke, differently on the two branches); then a first-order force lag tau_f(u) (the MR "force
  lag") and an optional inertia term m_eff dv/dt. Defaults: q_A = p_c0 = 1, q_k = q_kappa = 0,
  m_eff = 0, n = 2 fixed; p_c1, p_alpha, kappa_x, kappa_z, a_dir constant and tau_f piecewise, fitted
  (with p_c1 = 1, p_alpha = 0 and no stiffness, tilt, asymmetry or lag the loop shape is self-similar
  in (x/X, v/V)). X is half the travel between the last two displacement extremes and V the largest
  |v| in that half-cycle, tracked causally in the kernel state (``kernels.track_amplitudes``); they
  mean stroke and velocity amplitude for roughly periodic motion, and the last half-cycle's on a road.
  m_eff is fixed at 0 by default: only fast tests identify it (fitted 8.9 kg on all UTFSM tests, but
  without the 3 Hz tests it is unconstrained and the 3 Hz prediction error doubles).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from pzdrig.identify import kernels

DEPENDENCE_KINDS = ("constant", "linear", "quadratic", "piecewise")
MODEL_NAMES = ("viscous", "bingham", "tanh", "bouc-wen", "spencer", "spencer-scaled")


# fixed parameters when none are given (spencer-scaled: the self-similar scaling, see base_params)
DEFAULT_FIXED = {"bouc-wen": {"n": 1.0}, "spencer": {"n": 1.0},
                 "spencer-scaled": {"n": 2.0, "q_A": 1.0, "p_c0": 1.0, "q_k": 0.0, "q_kappa": 0.0, "m_eff": 0.0}}


# spencer-scaled: alpha, c0, c1, A, k0, k1 are the values at stroke X = x_ref and velocity amplitude V = v_ref
REFERENCE_AMPLITUDES = {"x_ref": 0.01, "v_ref": 0.1}


@dataclass(frozen=True)
class ParamSpec:
    """One base parameter: name, unit, bounds (SI), default, and whether it is searched in log scale."""

    name: str
    unit: str
    lo: float
    hi: float
    default: float
    log: bool = False
    description: str = ""


@dataclass(frozen=True)
class Scales:
    """Data scales that set the default bounds: max |F| (N), max |v| (m/s), max |x| (m)."""

    force_n: float
    velocity_m_s: float
    displacement_m: float


def base_params(model: str, s: Scales) -> list[ParamSpec]:
    """The base parameters of ``model`` with bounds scaled to the data."""
    f, v, x = s.force_n, s.velocity_m_s, s.displacement_m
    c_ref = f / v
    f0 = ParamSpec("f0", "N", -0.3 * f, 0.3 * f, 0.0, False, "force offset")
    if model == "viscous":
        return [ParamSpec("c", "N*s/m", 1e-3 * c_ref, 20 * c_ref, c_ref, True, "viscous damping"), f0]
    if model == "bingham":
        return [ParamSpec("fc", "N", 0.0, 2 * f, 0.5 * f, False, "yield (friction) force"),
                ParamSpec("c0", "N*s/m", 1e-3 * c_ref, 20 * c_ref, 0.5 * c_ref, True, "post-yield damping"),
                f0]
    if model == "tanh":
        return [ParamSpec("c", "N*s/m", 1e-3 * c_ref, 20 * c_ref, 0.3 * c_ref, True, "viscous damping"),
                ParamSpec("k", "N/m", -2 * f / x, 2 * f / x, 0.0, False, "stiffness"),
                ParamSpec("alpha", "N", 0.0, 2 * f, 0.5 * f, False, "hysteretic force scale"),
                ParamSpec("beta", "s/m", 0.3 / v, 3e3 / v, 30 / v, True, "velocity scale of tanh"),
                ParamSpec("delta", "1", -3.0, 3.0, 0.0, False, "displacement-sign shift of tanh"),
                f0]
    hyst = [ParamSpec("A", "1/m", 1.0 / x, 1e4 / x, 100.0 / x, True, "pre-yield slope of z (1/yield disp.)"),
            ParamSpec("gamma_frac", "1", 0.0, 10.0, 0.5, False, "gamma/(beta+gamma)"),
            ParamSpec("n", "1", 1.0, 4.0, 2.0, False, "Bouc-Wen exponent")]
    if model == "bouc-wen":
        return [ParamSpec("c0", "N*s/m", 1e-3 * c_ref, 20 * c_ref, 0.3 * c_ref, True, "viscous damping"),
                ParamSpec("k0", "N/m", 0.0, 2 * f / x, 0.01 * f / x, False, "stiffness (>= 0: a negative one "
                          "destabilises the closed loop)"),
                ParamSpec("alpha", "N", 0.0, 2 * f, 0.5 * f, False, "hysteretic force scale"),
                *hyst, f0]
    if model in ("spencer", "spencer-scaled"):
        out = [ParamSpec("alpha", "N", 0.0, 3 * f, 0.5 * f, False, "hysteretic force scale"),
               ParamSpec("c0", "N*s/m", 1e-3 * c_ref, 20 * c_ref, 0.3 * c_ref, True, "high-velocity damping"),
               ParamSpec("k0", "N/m", 0.0, 2 * f / x, 0.01 * f / x, False, "stiffness in the y branch"),
               ParamSpec("c1", "N*s/m", 1e-2 * c_ref, 1e3 * c_ref, 10 * c_ref, True, "low-velocity roll-off damping"),
               ParamSpec("k1", "N/m", 0.0, 2 * f / x, 0.01 * f / x, False, "accumulator stiffness (>= 0)"),
               *hyst, f0]
        if model == "spencer-scaled":
            out += [ParamSpec("p_c1", "1", 0.0, 2.0, 1.0, False, "exponent: c1 ~ (v_ref / V)^p_c1"),
                    ParamSpec("q_A", "1", 0.0, 2.0, 0.0, False, "exponent: A ~ (x_ref / X)^q_A"),
                    ParamSpec("v_ref", "m/s", 1e-3 * v, 10 * v, v, True, "reference velocity amplitude"),
                    ParamSpec("x_ref", "m", 1e-3 * x, 10 * x, x, True, "reference stroke amplitude"),
                    ParamSpec("p_alpha", "1", -1.0, 1.0, 0.0, False, "exponent: alpha ~ (v_ref / V)^p_alpha"),
                    ParamSpec("p_c0", "1", -1.0, 2.0, 0.0, False, "exponent: c0 ~ (v_ref / V)^p_c0"),
                    ParamSpec("q_k", "1", 0.0, 2.0, 0.0, False, "exponent: k0, k1 ~ (x_ref / X)^q_k"),
                    ParamSpec("tau_f", "s", 0.0, 0.05, 0.002, False, "force lag time constant (first order)"),
                    ParamSpec("kappa_x", "1/m", -0.5 / x, 0.5 / x, 0.0, False,
                              "force tilt along the stroke: force x (1 - (kappa_x + kappa_z z) x)"),
                    ParamSpec("kappa_z", "1/m", -0.5 / x, 0.5 / x, 0.0, False,
                              "branch-dependent part of the tilt (z = +1 rising, -1 falling branch)"),
                    ParamSpec("q_kappa", "1", 0.0, 1.0, 0.0, False,
                              "exponent: tilt ~ (x_ref / X)^q_kappa (1: the tilt scales with the stroke)"),
                    ParamSpec("a_dir", "1", -0.8, 0.8, 0.0, False,
                              "direction asymmetry of A: A (1 + a_dir) rising, A (1 - a_dir) falling stroke"),
                    ParamSpec("m_eff", "kg", -2 * f * x / v ** 2, 2 * f * x / v ** 2, 0.0, False,
                              "effective mass (fluid in the bypass, moving parts): m_eff dv/dt")]
        return out
    raise ValueError(f"unknown model '{model}' (choose from {MODEL_NAMES})")


def default_dependence(model: str, n_levels: int) -> dict[str, str]:
    """Input dependence used when none is given: the force-scale and damping terms follow the levels."""
    kind = "constant" if n_levels < 2 else ("linear" if n_levels == 2 else "piecewise")
    if n_levels > kernels.MAX_KNOTS:
        kind = "quadratic"
    varying = {"viscous": ("c", "f0"), "bingham": ("fc", "c0", "f0"), "tanh": ("c", "alpha", "k", "f0"),
               "bouc-wen": ("c0", "alpha", "k0", "f0"), "spencer": ("alpha", "c0", "c1", "f0"),
               "spencer-scaled": ("alpha", "c0", "c1", "f0", "tau_f")}[model]
    return {name: kind for name in varying}


@dataclass(frozen=True)
class FreeParam:
    """A fitted quantity: base parameter ``base`` at knot ``knot`` (None for a constant)."""

    name: str
    base: str
    knot: float | None
    spec: ParamSpec


@dataclass
class DamperModel:
    """A model, its parameter dependence on u, fixed values, and (once fitted) the fitted values."""

    name: str
    specs: list[ParamSpec]
    levels: list[float]
    dependence: dict[str, str] = field(default_factory=dict)
    fixed: dict[str, float] = field(default_factory=dict)
    input_lag_s: float = 0.0
    values: dict[str, float] = field(default_factory=dict)  # FreeParam.name -> value
    substep_criterion: float = 0.5
    max_substeps: int = 200
    substep_rate_ref: float = 0.0  # > 0: fixed sub-step rate reference (smooth residuals while fitting)

    @classmethod
    def create(cls, name: str, scales: Scales, levels: list[float], dependence: dict[str, str] | None = None,
               fixed: dict[str, float] | None = None, input_lag_s: float = 0.0) -> DamperModel:
        specs = base_params(name, scales)
        levels = sorted({float(u) for u in levels})
        dep = default_dependence(name, len(levels)) if dependence is None else dict(dependence)
        names = {s.name for s in specs}
        for key, kind in dep.items():
            if key not in names:
                raise ValueError(f"model '{name}' has no parameter '{key}' (has {sorted(names)})")
            if kind not in DEPENDENCE_KINDS:
                raise ValueError(f"dependence '{kind}' for '{key}' is not one of {DEPENDENCE_KINDS}")
        if fixed is None:
            fixed = dict(DEFAULT_FIXED.get(name, {}))
        # reference amplitudes are conventions, not fit variables (fixed so that values compare across data)
        fixed = {**{k: v for k, v in REFERENCE_AMPLITUDES.items() if k in names}, **fixed}
        model = cls(name=name, specs=specs, levels=levels, dependence=dep, fixed=dict(fixed),
                    input_lag_s=input_lag_s)
        model.values = {p.name: p.spec.default for p in model.free_params()}
        return model

    def spec(self, base: str) -> ParamSpec:
        return next(s for s in self.specs if s.name == base)

    def knots_of(self, base: str) -> list[float]:
        kind = self.dependence.get(base, "constant")
        lo, hi = self.levels[0], self.levels[-1]
        if kind == "constant" or hi == lo:
            return []
        if kind == "linear":
            return [lo, hi]
        if kind == "quadratic":
            return [lo, 0.5 * (lo + hi), hi]
        return list(self.levels)

    def free_params(self) -> list[FreeParam]:
        out: list[FreeParam] = []
        for spec in self.specs:
            if spec.name in self.fixed:
                continue
            knots = self.knots_of(spec.name)
            if not knots:
                out.append(FreeParam(spec.name, spec.name, None, spec))
            for knot in knots:
                out.append(FreeParam(f"{spec.name}[u={knot:g}]", spec.name, knot, spec))
        return out

    def with_values(self, values: dict[str, float]) -> DamperModel:
        return replace(self, values=dict(values))

    def base_value(self, base: str, u: float) -> float:
        """Value of a base parameter at input u (python-side, same rule as the kernel)."""
        coeffs = self.coeffs()
        index = [s.name for s in self.specs].index(base)
        return float(kernels.param(coeffs, index, float(u)))

    def coeffs(self, values: dict[str, float] | None = None) -> np.ndarray:
        """The kernel coefficient vector (see identify.kernels)."""
        vals = self.values if values is None else values
        out = np.zeros(kernels.HEADER + kernels.BLOCK * len(self.specs))
        out[0] = kernels.MODEL_IDS[self.name]
        out[1] = len(self.specs)
        out[2] = self.input_lag_s
        out[3] = self.substep_criterion
        out[4] = self.max_substeps
        out[5] = self.substep_rate_ref
        for i, spec in enumerate(self.specs):
            b = kernels.HEADER + kernels.BLOCK * i
            vo = b + 2 + kernels.MAX_KNOTS
            if spec.name in self.fixed:
                out[b], out[b + 1], out[vo] = 0.0, 1.0, self.fixed[spec.name]
                continue
            knots = self.knots_of(spec.name)
            if not knots:
                out[b], out[b + 1], out[vo] = 0.0, 1.0, vals[spec.name]
                continue
            ys = np.array([vals[f"{spec.name}[u={k:g}]"] for k in knots])
            kind = self.dependence[spec.name]
            if kind == "piecewise":
                out[b], out[b + 1] = 2.0, len(knots)
                out[b + 2:b + 2 + len(knots)] = knots
                out[vo:vo + len(knots)] = ys
            else:
                poly = np.polyfit(np.asarray(knots), ys, len(knots) - 1)[::-1]  # c0, c1, c2
                out[b], out[b + 1] = 1.0, len(poly)
                out[vo:vo + len(poly)] = poly
        return out

    def simulate(self, time_s: np.ndarray, displacement_m: np.ndarray, velocity_m_s: np.ndarray,
                 input_u: np.ndarray, values: dict[str, float] | None = None) -> np.ndarray:
        """Force (N) over one record, starting from a fresh state at the first sample."""
        t = np.ascontiguousarray(time_s, float)
        out = np.empty_like(t)
        kernels.simulate_records(self.coeffs(values), t, np.ascontiguousarray(displacement_m, float),
                                 np.ascontiguousarray(velocity_m_s, float),
                                 np.ascontiguousarray(input_u, float), np.array([0, len(t)]), out)
        return out

    def describe(self) -> dict:
        return {"model": self.name, "levels": self.levels, "dependence": self.dependence, "fixed": self.fixed,
                "input_lag_s": self.input_lag_s,
                "parameters": [{"name": p.name, "base": p.base, "knot_u": p.knot, "unit": p.spec.unit,
                                "lo": p.spec.lo, "hi": p.spec.hi, "value": self.values.get(p.name)}
                               for p in self.free_params()]}
