"""Grey-box PZD model: the declaration of its parameters, its coefficient vector and its identification.

The kernel and the chain's equations are in ``identify.kernel_pzd``. Parameters are named, with units
and physical bounds (``PZD_PARAMS``); their starting values come from generic magnitudes scaled to
the records (``initial_values``), never from a simulator. ``fit_pzd`` identifies them from records
(objects with ``time_s``, ``displacement_m``, ``velocity_m_s``, ``force_n`` and the commanded voltage
``voltage_command_v`` or ``input_u``, V per sample: the command in force over the interval ending at
the sample) by ``scipy.optimize.least_squares`` on the force, each record weighted by 1/std(F).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pzdrig.identify import kernel_pzd as kp
from scipy.optimize import least_squares

H_MAX_S = 2e-4  # longest internal sub-step (5 per 1 ms sample)


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, unit, bounds (SI), generic default (0: scaled from the data), log search."""

    name: str
    unit: str
    lo: float
    hi: float
    default: float
    log: bool = False
    description: str = ""


# in the kernel's slot order (identify.kernel_pzd.P_*)
PZD_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("amp_tau_s", "s", 2e-5, 5e-3, 5e-4, True, "amplifier small-signal time constant"),
    ParamSpec("amp_rate_v_s", "V/s", 1e3, 1e6, 2e4, True, "amplifier rate limit (slew or current limit)"),
    ParamSpec("stack_tau_s", "s", 1e-4, 3e-2, 2e-3, True, "stack (mechanical + valve) lag"),
    ParamSpec("hyst_alpha", "1", 0.0, 0.8, 0.1, False, "Bouc-Wen alpha of the stack"),
    ParamSpec("hyst_beta_per_v", "1/V", 0.0, 0.1, 0.005, False, "Bouc-Wen beta"),
    ParamSpec("hyst_gamma_per_v", "1/V", -0.1, 0.1, 0.0, False, "Bouc-Wen gamma"),
    ParamSpec("gap_kappa_per_v", "1/V", 1e-4, 2.0 / 150.0, 0.8 / 150.0, False,
              "valve closing per volt (fraction of the open gap)"),
    ParamSpec("gap_min", "1", 1e-3, 0.5, 0.05, True, "mechanical stop (fraction of the open gap)"),
    ParamSpec("c_lam_n_s_m", "N*s/m", 1.0, 1e6, 0.0, True, "laminar gap resistance at the open gap"),
    ParamSpec("c_turb_n_s2_m2", "N*s^2/m^2", 1.0, 1e7, 0.0, True, "orifice resistance at the open gap"),
    ParamSpec("k1_n_m", "N/m", 1e5, 1e9, 0.0, True, "chamber 1 (cap side) hydraulic stiffness at x = 0"),
    ParamSpec("k2_n_m", "N/m", 1e5, 1e9, 0.0, True, "chamber 2 (rod side) hydraulic stiffness at x = 0"),
    ParamSpec("l1_m", "m", 0.02, 10.0, 0.3, True, "chamber 1 effective length (K1 = k1 / (1 + x/l1))"),
    ParamSpec("l2_m", "m", 0.02, 10.0, 0.3, True, "chamber 2 effective length (K2 = k2 / (1 - x/l2))"),
    ParamSpec("area_ratio", "1", 0.2, 1.0, 0.7, False, "rod-side / cap-side piston area"),
    ParamSpec("acc_g_m_s_n", "m/(s*N)", 1e-5, 10.0, 0.0, True, "accumulator port conductance"),
    ParamSpec("acc_k_n_m", "N/m", 1.0, 1e7, 0.0, True, "accumulator gas stiffness"),
    ParamSpec("shuttle_n", "N", 1.0, 1e3, 10.0, True, "shuttle switching width (smoothing)"),
    ParamSpec("f0_n", "N", -1e4, 1e4, 0.0, False, "static (gas) force"),
    ParamSpec("fc_n", "N", 0.0, 1e4, 0.0, False, "seal Coulomb friction"),
    ParamSpec("vs_m_s", "m/s", 1e-4, 0.1, 0.0, True, "friction regularisation velocity"),
    ParamSpec("bv_n_s_m", "N*s/m", 0.0, 1e5, 0.0, False, "seal viscous friction"),
)
PARAM_NAMES = tuple(s.name for s in PZD_PARAMS)
DEFAULT_FIXED = {"shuttle_n": 10.0}


def _command(record) -> np.ndarray:
    u = getattr(record, "voltage_command_v", None)
    return np.asarray(record.input_u if u is None else u, float)


def initial_values(records: list) -> dict[str, float]:
    """Starting values: generic magnitudes scaled by the records' force and velocity scales."""
    f = np.concatenate([np.asarray(r.force_n, float) for r in records])
    v = np.concatenate([np.asarray(r.velocity_m_s, float) for r in records])
    f_s, v_s = float(np.std(f)), float(np.std(v))
    f_rest = float(np.mean([np.asarray(r.force_n, float)[0] for r in records]))
    out = {s.name: s.default for s in PZD_PARAMS}
    out.update({"c_lam_n_s_m": 0.05 * f_s / v_s, "c_turb_n_s2_m2": 0.05 * f_s / v_s**2,
                "k1_n_m": f_s / 1e-4, "k2_n_m": f_s / 1e-4, "acc_g_m_s_n": 10.0 * v_s / f_s,
                "acc_k_n_m": 0.02 * f_s / 0.01, "f0_n": f_rest, "fc_n": 0.005 * f_s, "vs_m_s": 0.02 * v_s,
                "bv_n_s_m": 0.005 * f_s / v_s})
    return out


@dataclass
class PzdModel:
    """Parameter values (SI, by name) and the kernel coefficient vector they make."""

    values: dict[str, float]
    h_max_s: float = H_MAX_S
    fit_info: dict = field(default_factory=dict)

    def coeffs(self, values: dict[str, float] | None = None) -> np.ndarray:
        vals = self.values if values is None else values
        out = np.zeros(kp.PZD_HEADER + kp.N_PZD_PARAMS)
        out[0] = kp.PZD_MODEL_ID
        out[1] = kp.N_PZD_PARAMS
        out[kp.PZD_H_MAX] = self.h_max_s
        out[kp.PZD_HEADER:] = [vals[name] for name in PARAM_NAMES]
        return out

    def simulate(self, records: list, values: dict[str, float] | None = None) -> list[np.ndarray]:
        """Model force (N) of each record, each from a fresh state at its first sample."""
        t, x, v, u, starts = _concat(records)
        out = np.empty(len(t))
        kp.pzd_simulate(self.coeffs(values), t, x, v, u, starts, out)
        return [out[starts[i]:starts[i + 1]] for i in range(len(records))]


def _concat(records: list) -> tuple[np.ndarray, ...]:
    starts = np.concatenate([[0], np.cumsum([len(r.time_s) for r in records])]).astype(np.int64)
    cat = [np.ascontiguousarray(np.concatenate([np.asarray(getattr(r, k), float) for r in records]))
           for k in ("time_s", "displacement_m", "velocity_m_s")]
    u = np.ascontiguousarray(np.concatenate([_command(r) for r in records]))
    return cat[0], cat[1], cat[2], u, starts


def nrmse(predicted: np.ndarray, measured: np.ndarray) -> float:
    """RMSE / std(measured)."""
    measured = np.asarray(measured, float)
    return float(np.sqrt(np.mean((np.asarray(predicted) - measured) ** 2)) / np.std(measured))


def fit_pzd(records: list, start: dict[str, float] | None = None, fixed: dict[str, float] | None = None,
            max_nfev: int = 400, skip_s: float = 0.0) -> PzdModel:
    """Identify the model from ``records`` (force least squares, bounded, log scaling where declared).

    ``start``: starting values (default ``initial_values``); ``fixed``: parameters held (default
    ``DEFAULT_FIXED``); ``skip_s``: seconds at the start of each record left out of the cost."""
    t0 = time.perf_counter()
    fixed = dict(DEFAULT_FIXED if fixed is None else fixed)
    vals = {**initial_values(records), **(start or {}), **fixed}
    free = [s for s in PZD_PARAMS if s.name not in fixed]
    t, x, v, u, starts = _concat(records)
    f_meas = np.concatenate([np.asarray(r.force_n, float) for r in records])
    weight = np.empty(len(t))
    for i, r in enumerate(records):
        seg = slice(starts[i], starts[i + 1])
        keep = (np.asarray(r.time_s) - r.time_s[0]) >= skip_s
        weight[seg] = keep / (np.std(np.asarray(r.force_n, float)) * np.sqrt(max(keep.sum(), 1)))
    model = PzdModel(dict(vals))
    out = np.empty(len(t))

    def to_theta(spec: ParamSpec, value: float) -> float:
        return np.log(value) if spec.log else value / max(abs(spec.hi - spec.lo), 1e-30)

    def from_theta(theta: np.ndarray) -> dict[str, float]:
        cur = dict(vals)
        for spec, th in zip(free, theta, strict=True):
            cur[spec.name] = float(np.exp(th)) if spec.log else float(th * max(abs(spec.hi - spec.lo), 1e-30))
        return cur

    lo = np.array([to_theta(s, s.lo) if not s.log else np.log(s.lo) for s in free])
    hi = np.array([to_theta(s, s.hi) if not s.log else np.log(s.hi) for s in free])
    theta0 = np.clip([to_theta(s, vals[s.name]) for s in free], lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))

    def residual(theta: np.ndarray) -> np.ndarray:
        kp.pzd_simulate(model.coeffs(from_theta(theta)), t, x, v, u, starts, out)
        r = (out - f_meas) * weight
        return np.where(np.isfinite(r), r, 1e3)

    sol = least_squares(residual, theta0, bounds=(lo, hi), x_scale=1.0, max_nfev=max_nfev, diff_step=1e-4)
    model.values = from_theta(sol.x)
    model.fit_info = {"cost": float(sol.cost), "nfev": int(sol.nfev), "status": int(sol.status),
                      "message": str(sol.message), "fit_time_s": time.perf_counter() - t0,
                      "samples": int(len(t)), "free": [s.name for s in free], "fixed": fixed}
    return model
