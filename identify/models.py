"""The damper model family behind one interface.

Every model has named base parameters (``ParamSpec``: unit, bounds, default, log scaling) and each
base parameter depends on the control input u in one of four ways (``DEPENDENCE_KINDS``):

- ``constant``: one value;
- ``linear``: values at the lowest and highest level (named ``alpha[u=0]``, ``alpha[u=1]``);
- ``quadratic``: values at the lowest, middle and highest level;
- ``piecewise``: one value at each tested level, linear in between, clamped outside.

Fit parameters are these knot values, so each has the physical bounds of its base parameter.
``DamperModel.simulate(t, x, v, u)`` runs the numba kernel (``identify.kernels``). The models are
declared once (``identify.model_decl``, ``identify.model_registry``): names, units, bounds, defaults
and dependence of their parameters, fixed defaults, state slots and kernel; everything here derives
from those declarations. The input dynamics (lag ``input_lag_s``, rate limit ``input_rate_limit_per_s``)
are model attributes, fit variables too when named in ``free_inputs``.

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
from pzdrig.identify.model_decl import INPUT_PARAMS, ModelDecl, ParamDecl, Scales, bound_value
from pzdrig.identify.model_registry import DECLARATIONS, MODEL_NAMES, declaration

__all__ = ["DEFAULT_FIXED", "DEPENDENCE_KINDS", "MODEL_NAMES", "REFERENCE_AMPLITUDES", "DamperModel", "FreeParam",
           "ParamSpec", "Scales", "base_params", "default_dependence"]

DEPENDENCE_KINDS = ("constant", "linear", "quadratic", "piecewise")

# fixed parameters when none are given (from the declarations; spencer-scaled: the self-similar scaling)
DEFAULT_FIXED = {d.name: d.default_fixed() for d in DECLARATIONS if d.default_fixed()}

# spencer-scaled: alpha, c0, c1, A, k0, k1 are the values at stroke X = x_ref and velocity amplitude V = v_ref
REFERENCE_AMPLITUDES = {k: v for d in DECLARATIONS for k, v in d.conventions.items()}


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


def param_spec(p: ParamDecl, s: Scales) -> ParamSpec:
    """A declared parameter with its bounds and default for the data scales ``s``."""
    return ParamSpec(p.name, p.unit, bound_value(p.lo, s), bound_value(p.hi, s), bound_value(p.default, s),
                     p.log, p.description)


def base_params(model: str, s: Scales) -> list[ParamSpec]:
    """The base parameters of ``model`` with bounds scaled to the data."""
    return [param_spec(p, s) for p in declaration(model).params]


def default_dependence(model: str, n_levels: int) -> dict[str, str]:
    """Input dependence used when none is given: the force-scale and damping terms follow the levels."""
    kind = "constant" if n_levels < 2 else ("linear" if n_levels == 2 else "piecewise")
    if n_levels > kernels.MAX_KNOTS:
        kind = "quadratic"
    return {name: kind for name in declaration(model).varying()}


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
    input_rate_limit_per_s: float = 0.0  # max |du_eff/dt| (input units/s); 0 = none
    free_inputs: tuple[str, ...] = ()  # input dynamics fitted with the rest ("input_lag_s", ...)
    input_specs: tuple[ParamSpec, ...] = ()  # their bounds (from model_decl.INPUT_PARAMS)

    @classmethod
    def create(cls, name: str, scales: Scales, levels: list[float], dependence: dict[str, str] | None = None,
               fixed: dict[str, float] | None = None, input_lag_s: float = 0.0,
               input_rate_limit_per_s: float = 0.0, free_inputs: tuple[str, ...] = ()) -> DamperModel:
        """A model with default values; ``free_inputs`` names the input dynamics parameters
        (``input_lag_s``, ``input_rate_limit_per_s``) that are fit variables, the others keep the values given."""
        decl: ModelDecl = declaration(name)
        specs = base_params(name, scales)
        levels = sorted({float(u) for u in levels})
        unknown = set(free_inputs) - {p.name for p in INPUT_PARAMS}
        if unknown:
            raise ValueError(f"free_inputs {sorted(unknown)} are not input dynamics parameters "
                             f"({[p.name for p in INPUT_PARAMS]})")
        span = levels[-1] - levels[0] if levels[-1] > levels[0] else 1.0
        input_scales = replace(scales, input_span=span)
        input_specs = tuple(param_spec(p, input_scales) for p in INPUT_PARAMS)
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
        fixed = {**decl.conventions, **fixed}
        model = cls(name=name, specs=specs, levels=levels, dependence=dep, fixed=dict(fixed),
                    input_lag_s=input_lag_s, input_rate_limit_per_s=input_rate_limit_per_s,
                    free_inputs=tuple(free_inputs), input_specs=input_specs)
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
        for spec in self.input_specs:
            if spec.name in self.free_inputs:
                out.append(FreeParam(spec.name, spec.name, None, spec))
        return out

    def input_dynamics(self, values: dict[str, float] | None = None) -> tuple[float, float]:
        """(input lag tau in s, input rate limit in input units/s): from ``values`` for the free ones."""
        vals = self.values if values is None else values
        lag = vals["input_lag_s"] if "input_lag_s" in self.free_inputs else self.input_lag_s
        rate = (vals["input_rate_limit_per_s"] if "input_rate_limit_per_s" in self.free_inputs
                else self.input_rate_limit_per_s)
        return float(lag), float(rate)

    def with_values(self, values: dict[str, float]) -> DamperModel:
        """A copy with these fit values (free input dynamics parameters also set the attributes)."""
        lag, rate = self.input_dynamics(values)
        return replace(self, values=dict(values), input_lag_s=lag, input_rate_limit_per_s=rate)

    def base_value(self, base: str, u: float) -> float:
        """Value of a base parameter at input u (python-side, same rule as the kernel)."""
        coeffs = self.coeffs()
        index = [s.name for s in self.specs].index(base)
        return float(kernels.param(coeffs, index, float(u)))

    def coeffs(self, values: dict[str, float] | None = None) -> np.ndarray:
        """The kernel coefficient vector (see identify.kernels)."""
        vals = self.values if values is None else values
        out = np.zeros(kernels.HEADER + kernels.BLOCK * len(self.specs))
        h = kernels.H
        out[h.MODEL_ID] = kernels.MODEL_IDS[self.name]
        out[h.N_PARAMS] = len(self.specs)
        out[h.INPUT_LAG_S], out[h.INPUT_RATE_LIMIT_PER_S] = self.input_dynamics(vals)
        out[h.SUBSTEP_CRITERION] = self.substep_criterion
        out[h.MAX_SUBSTEPS] = self.max_substeps
        out[h.FROZEN_RATE] = self.substep_rate_ref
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
                "input_lag_s": self.input_lag_s, "input_rate_limit_per_s": self.input_rate_limit_per_s,
                "parameters": [{"name": p.name, "base": p.base, "knot_u": p.knot, "unit": p.spec.unit,
                                "lo": p.spec.lo, "hi": p.spec.hi, "value": self.values.get(p.name)}
                               for p in self.free_params()]}
