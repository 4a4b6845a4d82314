"""The input lag: the first-order time constant tau (s) between the control input u and the damper's
response (the kernels filter u by tau before the parameters see it, `identify.kernels.step`).

Constant-input tests cannot identify tau: with u constant the model's force does not depend on it. A
record whose input changes while the damper moves (steps, a square wave, a random input; the input
column of the file carries it per sample) can. ``identify.fitting.fit`` fits tau with every other
parameter over all records; ``lag_from_fit`` turns that estimate (standard error and 95 % interval
from the fit's AR(p) sandwich covariance) into an ``InputLagFit`` and checks that the varying-input
records identify it (their error falls by at least ``MIN_GAIN`` against no lag).

``fit_input_lag`` (tau alone with the other parameters fixed, searched in log tau over
``TAU_BOUNDS_S``, profile interval) serves ``lag_implied_by``: the lag another force (e.g. a
simulator's noise-free truth) implies for a fitted model.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from pzdrig.identify.fit_start import varying_cost
from pzdrig.identify.models import DamperModel
from pzdrig.identify.preprocess import PreparedTest
from pzdrig.identify.uncertainty import ar_sandwich_covariance
from scipy.optimize import brentq, minimize_scalar

if TYPE_CHECKING:
    from pzdrig.identify.fitting import FitResult
    from pzdrig.identify.problem import Problem

TAU_BOUNDS_S = (1e-4, 0.5)
MIN_GAIN = 0.02  # tau is identified only if it lowers the cost by at least 2 % against tau at its bounds


@dataclass
class InputLagFit:
    """The identified input lag and what it rests on."""

    tau_s: float
    stderr_s: float
    ci95_s: tuple[float, float]
    cost: float                 # at tau (weighted squared residuals of the varying-input tests)
    cost_without_lag: float     # at tau = 0
    rmse_over_max: float        # RMS of the weighted residuals x sqrt(n tests): mean-square one-cycle style
    tests: list[str]
    at_bound: bool = False

    def to_dict(self) -> dict:
        out = asdict(self)
        out["ci95_s"] = list(self.ci95_s)
        return out


def _residuals(model: DamperModel, tests: list[PreparedTest], tau_s: float) -> np.ndarray:
    lagged = replace(model, input_lag_s=float(tau_s))
    out = []
    for t in tests:
        sl = t.steady_slice
        predicted = lagged.simulate(t.time_s, t.displacement_m, t.velocity_m_s, t.input_u)[sl]
        measured = t.force_n[sl]
        out.append((predicted - measured) / (np.max(np.abs(measured)) * np.sqrt(len(measured))))
    return np.concatenate(out)


def fit_input_lag(model: DamperModel, tests: list[PreparedTest]) -> InputLagFit | None:
    """tau from the varying-input ``tests`` with the other parameters of ``model`` fixed; None when the
    tests do not identify it (the cost changes less than MIN_GAIN between the bounds and the optimum)."""
    lo, hi = np.log(TAU_BOUNDS_S[0]), np.log(TAU_BOUNDS_S[1])

    def cost(log_tau: float) -> float:
        r = _residuals(model, tests, float(np.exp(log_tau)))
        return float(r @ r)

    # coarse grid first (the cost can have shallow side minima at long lags), then Brent around the best
    grid = np.linspace(lo, hi, 13)
    costs = [cost(g) for g in grid]
    i = int(np.argmin(costs))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    best = minimize_scalar(cost, bounds=(a, b), method="bounded", options={"xatol": 1e-3})
    log_tau = float(best.x) if best.fun <= costs[i] else float(grid[i])
    c_best = min(float(best.fun), costs[i])
    c_zero = float(np.sum(_residuals(model, tests, 0.0) ** 2))
    worst_end = max(costs[0], costs[-1], c_zero)
    if c_best > (1.0 - MIN_GAIN) * worst_end:
        return None
    tau = float(np.exp(log_tau))
    step = 0.02 * tau
    r = _residuals(model, tests, tau)
    jac = ((_residuals(model, tests, tau + step) - _residuals(model, tests, tau - step)) / (2 * step))[:, None]
    offsets = np.cumsum([0] + [t.steady_slice.stop - t.steady_slice.start for t in tests])
    cov, _factor = ar_sandwich_covariance(jac, r, offsets)
    stderr = float(np.sqrt(max(cov[0, 0], 0.0)))
    jtj = float(jac[:, 0] @ jac[:, 0])
    return InputLagFit(tau_s=tau, stderr_s=stderr, ci95_s=_profile_interval(cost, log_tau, c_best, stderr, jtj),
                       cost=c_best, cost_without_lag=c_zero, rmse_over_max=float(np.sqrt(c_best / len(tests))),
                       tests=[t.name for t in tests],
                       at_bound=bool(log_tau - lo < 0.05 or hi - log_tau < 0.05))


def _profile_interval(cost, log_tau: float, c_best: float, stderr: float, jtj: float) -> tuple[float, float]:
    """Where the cost rises by 1.96^2 J^T J se^2 on each side of tau (se from the noise model): the
    Wald interval tau +- 1.96 se for a cost quadratic in tau, asymmetric where it is not."""
    tau = float(np.exp(log_tau))
    if not np.isfinite(stderr) or stderr <= 0 or jtj <= 0:
        return (tau, tau)
    target = c_best + 1.96 ** 2 * jtj * stderr ** 2

    def side(edge: float) -> float:
        if cost(edge) < target:
            return float(np.exp(edge))
        return float(np.exp(brentq(lambda s: cost(s) - target, *sorted((log_tau, edge)), xtol=1e-4)))

    lo_b, hi_b = np.log(TAU_BOUNDS_S[0]), np.log(TAU_BOUNDS_S[1])
    return (side(lo_b), side(hi_b))


def lag_implied_by(model: DamperModel, tests: list[PreparedTest], forces: list[np.ndarray]) -> InputLagFit | None:
    """The lag that other forces for the same records imply for ``model`` (e.g. a simulator's noise-free
    truth, one array per test): ``fit_input_lag`` on copies of the varying-input ``tests`` whose force
    is replaced by the matching entry of ``forces``."""
    swapped = [replace(t, force_n=np.asarray(f, float)) for t, f in zip(tests, forces, strict=True)
               if t.input_varies]
    return fit_input_lag(model, swapped)


def lag_from_fit(result: FitResult, problem: Problem, tests: list[PreparedTest]) -> None:
    """Set ``result.input_lag`` from the fitted ``input_lag_s`` estimate, or, when the varying-input
    records' error falls by less than MIN_GAIN against no lag, warn and set the model's lag to 0."""
    est = next(e for e in result.estimates if e.name == "input_lag_s")
    model = result.model
    names = [t.name for t in tests if t.input_varies]
    c_fit = varying_cost(model, problem.windows, model.values, input_lag_s=est.value)
    c_zero = varying_cost(model, problem.windows, model.values, input_lag_s=0.0)
    if c_fit > (1.0 - MIN_GAIN) * c_zero:
        result.warnings.append(f"input lag: not identified by the varying-input tests {names} (the force error "
                               f"changes < {100 * MIN_GAIN:.0f} % with it; fitted {est.value:.3g} s, set to 0)")
        model.input_lag_s = 0.0
        return
    result.input_lag = InputLagFit(tau_s=est.value, stderr_s=est.stderr, ci95_s=tuple(est.ci95), cost=c_fit,
                                   cost_without_lag=c_zero, rmse_over_max=float(np.sqrt(c_fit / max(len(names), 1))),
                                   tests=names, at_bound=est.at_bound)
    if est.at_bound:
        result.warnings.append(f"input lag: {est.value:.4g} s is at a bound of its search range")
