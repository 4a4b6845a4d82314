"""Fitting: global search (differential evolution) then scipy least_squares; per-level and global.

``fit(model_name, tests, seed=...)`` fits, level by level and then one global model across all
levels, and returns a ``FitResult`` with standard errors and 95 % intervals from the Jacobian.
Deterministic for a given seed (DE seeded, least squares deterministic).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from pzdrig.identify.fit_start import (
    RATE_GRID_SPANS,
    fit_level,
    global_start,
    local_fit,
    range_knots,
    scan_dynamics,
    set_substep_reference,
)
from pzdrig.identify.input_lag import input_dynamics_from_fit
from pzdrig.identify.kernel_layout import MAX_KNOTS
from pzdrig.identify.models import DamperModel, Scales, default_dependence
from pzdrig.identify.preprocess import PreparedTest
from pzdrig.identify.problem import Problem, dvalue_dunit, from_unit
from pzdrig.identify.windows import record_windows
from threadpoolctl import threadpool_limits

__all__ = ["FitResult", "ParamEstimate", "data_scales", "fit", "global_start", "local_fit", "set_substep_reference",
           "summarise"]

if TYPE_CHECKING:
    from pzdrig.identify.input_lag import InputLagFit

CORRELATION_WARN = 0.95
RANGE_MARGIN = 0.02  # inputs beyond the levels by more than this fraction of their span: clamped dependence
Z95 = 1.959963984540054


@dataclass
class ParamEstimate:
    name: str
    unit: str
    value: float
    stderr: float
    ci95: tuple[float, float]
    at_bound: bool = False


@dataclass
class FitResult:
    """A fitted model plus its uncertainty and goodness of fit (on the fitting windows)."""

    model: DamperModel
    estimates: list[ParamEstimate]
    correlation: np.ndarray
    warnings: list[str]
    cost: float  # sum of squared weighted residuals
    n_residuals: int
    n_params: int
    aic: float
    bic: float
    nfev: int
    fit_time_s: float
    seed: int
    autocorr_factor: float
    per_level: dict[float, dict[str, float]] = field(default_factory=dict)
    tests: list[str] = field(default_factory=list)
    input_lag: InputLagFit | None = None  # when identified from varying-input tests

    def to_dict(self) -> dict:
        return {
            "model": self.model.describe(),
            "parameters": [{"name": e.name, "unit": e.unit, "value": e.value, "stderr": e.stderr,
                            "ci95": list(e.ci95), "at_bound": e.at_bound} for e in self.estimates],
            "correlation": {"names": [e.name for e in self.estimates], "matrix": self.correlation.tolist()},
            "warnings": self.warnings, "cost": self.cost, "n_residuals": self.n_residuals,
            "n_params": self.n_params, "aic": self.aic, "bic": self.bic, "nfev": self.nfev,
            "fit_time_s": self.fit_time_s, "seed": self.seed, "autocorr_factor": self.autocorr_factor,
            "per_level": {f"{u:g}": v for u, v in self.per_level.items()}, "tests": self.tests,
            "input_lag": self.input_lag.to_dict() if self.input_lag is not None else None,
        }


def data_scales(tests: list[PreparedTest]) -> Scales:
    return Scales(force_n=max(float(np.max(np.abs(t.force_n))) for t in tests),
                  velocity_m_s=max(float(np.max(np.abs(t.velocity_m_s))) for t in tests),
                  displacement_m=max(float(np.max(np.abs(t.displacement_m))) for t in tests))


def clamped_dependence(model_name: str, levels: list[float], tests: list[PreparedTest]) -> dict[str, str] | None:
    """The default input dependence, made piecewise (clamped outside the levels) where a record's input
    leaves the levels' range: a linear or quadratic law extrapolates there and can turn a damping
    negative (e.g. constant sines at 0 and 150 V, a random input down to -20 V); piecewise over 2 knots
    is the same line between them. None (the model's default) when every input stays within the levels."""
    lo = min(float(np.min(t.input_u)) for t in tests)
    hi = max(float(np.max(t.input_u)) for t in tests)
    margin = RANGE_MARGIN * (levels[-1] - levels[0])  # sensor noise on a constant input is no excursion
    if levels[0] - margin <= lo and hi <= levels[-1] + margin:
        return None
    dep = default_dependence(model_name, len(levels))
    return {k: ("piecewise" if v in ("linear", "quadratic") and len(levels) <= MAX_KNOTS else v) for k, v in dep.items()}


def _free_inputs(tests: list[PreparedTest], input_lag_s: float | None) -> tuple[str, ...]:
    """The input dynamics to fit with the rest: the lag unless given, and the rate limit; none when no
    record's input changes (constant inputs cannot identify them)."""
    if not any(t.input_varies for t in tests):
        return ()
    return (*(() if input_lag_s is not None else ("input_lag_s",)), "input_rate_limit_per_s")


def fit(model_name: str, tests: list[PreparedTest], seed: int = 0, dependence: dict[str, str] | None = None,
        fixed: dict[str, float] | None = None, input_lag_s: float | None = None, de_popsize: int = 8,
        de_maxiter: int = 40, points_per_cycle: int = 200,
        progress: Callable[[float, str], None] | None = None) -> FitResult:
    """One global fit of ``model_name`` over every record, whatever its kind (``identify.record_kind``):
    sines by their steady cycles, step and random records by chunks (``identify.windows``), each record
    weighted to count the same.

    Start: per-level fits of the constant-input sines (DE on the top level, then least squares level by
    level, each from its neighbour), the model's levels being theirs; without such tests, one
    constant-parameter fit over every record (DE, then least squares) and ``fit_start.RANGE_KNOTS``
    knots over the observed input range. Then least squares across all records; where some record's
    input changes, the input lag (unless ``input_lag_s`` is given) and the rate limit (where the model
    has one) are fitted with the rest, the lag started from a grid scan (``FitResult.input_lag``).

    BLAS runs single-threaded during the fit: the Jacobians are a few thousand x tens, where a thread
    pool costs more than it gains (an SVD took 20..130 ms instead of < 1 ms on 2 cores; same result)."""
    if not tests:
        raise ValueError("no tests to fit")
    with threadpool_limits(limits=1, user_api="blas"):
        return _fit(model_name, tests, seed, dependence, fixed, input_lag_s, de_popsize, de_maxiter,
                    points_per_cycle, progress)


def _start(model_name: str, tests: list[PreparedTest], scales: Scales, fixed: dict[str, float] | None, lag: float,
           seed: int, de_popsize: int, de_maxiter: int, points_per_cycle: int,
           report: Callable[[float, str], None]) -> tuple[list[float], dict[float, dict[str, float]]]:
    """(levels of the model, per-level start values)."""
    constant = [t for t in tests if t.kind == "sine" and not t.input_varies]
    if not constant:
        report(0.0, f"{model_name}: constant-parameter fit over {len(tests)} records")
        # a start only: half the DE budget (the global fit follows over every chunk)
        values, _cost = fit_level(model_name, tests, scales, fixed, lag, [], seed, de=True, popsize=de_popsize,
                                  maxiter=max(1, de_maxiter // 2), points_per_cycle=points_per_cycle)
        levels = range_knots(tests)
        return levels, {u: dict(values) for u in levels}
    levels = sorted({t.level for t in constant})
    per_level: dict[float, dict[str, float]] = {}
    previous: list[dict[str, float]] = []
    for i, u in enumerate(levels[::-1]):
        report(0.6 * i / len(levels), f"{model_name}: fitting level u={u:g}")
        values, _cost = fit_level(model_name, [t for t in constant if t.level == u], scales, fixed, lag,
                                  previous, seed + i, de=(i == 0), popsize=de_popsize, maxiter=de_maxiter,
                                  points_per_cycle=points_per_cycle)
        per_level[u] = values
        previous = [values]
    return levels, per_level


def _fit(model_name: str, tests: list[PreparedTest], seed: int, dependence: dict[str, str] | None,
         fixed: dict[str, float] | None, input_lag_s: float | None, de_popsize: int, de_maxiter: int,
         points_per_cycle: int, progress: Callable[[float, str], None] | None) -> FitResult:
    started = time.perf_counter()
    report = progress or (lambda _f, _m: None)
    scales = data_scales(tests)
    lag = input_lag_s or 0.0
    levels, per_level = _start(model_name, tests, scales, fixed, lag, seed, de_popsize, de_maxiter,
                               points_per_cycle, report)
    report(0.6, f"{model_name}: global fit over {len(tests)} records, {len(levels)} levels")
    if dependence is None:
        dependence = clamped_dependence(model_name, levels, tests)
    model = DamperModel.create(model_name, scales, levels, dependence=dependence, fixed=fixed, input_lag_s=lag)
    windows = record_windows(tests, points_per_cycle=points_per_cycle)
    problem = Problem(model, windows)
    start = global_start(model, per_level)
    set_substep_reference(model, start)
    free_inputs = _free_inputs(tests, input_lag_s)
    # with input dynamics to follow, this stage only needs the input dependence roughly
    z, cost = local_fit(problem, problem.unit_of(start), max_nfev=40 if free_inputs else 200)
    if free_inputs:
        values = problem.values(z)
        report(0.8, f"{model_name}: input dynamics with the rest")
        model = DamperModel.create(model_name, scales, levels, dependence=dependence, fixed=fixed, input_lag_s=lag,
                                   free_inputs=free_inputs)
        span = levels[-1] - levels[0] if levels[-1] > levels[0] else 1.0
        dyn = scan_dynamics(model, windows, {**values, "input_lag_s": lag, "input_rate_limit_per_s": 0.0}, span,
                            fit_lag="input_lag_s" in free_inputs, lag_s=lag)
        if dyn.get("input_rate_limit_per_s", 0.0) >= RATE_GRID_SPANS[-1] * span:
            # no rate limit within the data's rates: it has no gradient there, leave it out (0, none)
            free_inputs = tuple(n for n in free_inputs if n != "input_rate_limit_per_s")
            dyn.pop("input_rate_limit_per_s")
            model = DamperModel.create(model_name, scales, levels, dependence=dependence, fixed=fixed,
                                       input_lag_s=lag, free_inputs=free_inputs)
        problem = Problem(model, windows)
        set_substep_reference(model, {**values, **dyn})
        z, cost = local_fit(problem, problem.unit_of({**values, **dyn}))
    values = problem.values(z)
    set_substep_reference(model, values)
    z, cost = local_fit(problem, z, max_nfev=30)
    problem.apply(z)
    result = summarise(problem, z, seed, time.perf_counter() - started)
    result.per_level = {u: dict(v) for u, v in per_level.items()}
    result.tests = [t.name for t in tests]
    if free_inputs:
        input_dynamics_from_fit(result, problem, tests)
    model.substep_rate_ref = 0.0
    report(1.0, f"{model_name}: done")
    return result


def summarise(problem: Problem, z: np.ndarray, seed: int, fit_time_s: float) -> FitResult:
    """Uncertainty from the Jacobian at the solution: the sandwich covariance with a per-test AR(p)
    model of the residuals (``identify.uncertainty.ar_sandwich_covariance``; s^2 (J^T J)^-1 for white
    noise of equal level), so band-limited noise and tests at different sample rates are accounted for.
    ``autocorr_factor`` is the median per-test long-run variance over variance of that noise model."""
    from pzdrig.identify.uncertainty import ar_sandwich_covariance, window_offsets

    r = problem.residuals(z)
    jac = problem.jacobian(z)
    n, p = jac.shape
    cost = float(r @ r)
    jtj = jac.T @ jac
    cov_z, factor = ar_sandwich_covariance(jac, r, window_offsets(problem.windows))
    se_z = np.sqrt(np.clip(np.diag(cov_z), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov_z / np.outer(se_z, se_z)
    corr = np.nan_to_num(corr)
    estimates = []
    warnings = []
    for i, fp in enumerate(problem.free):
        value = from_unit(fp, z[i])
        se = abs(dvalue_dunit(fp, z[i])) * se_z[i]
        # the interval in the fit variable, capped at 10 box widths (keeps log-scaled bounds finite)
        ci = (from_unit(fp, max(z[i] - Z95 * se_z[i], -10.0)), from_unit(fp, min(z[i] + Z95 * se_z[i], 11.0)))
        at_bound = bool(z[i] < 1e-6 or z[i] > 1 - 1e-6)
        if at_bound:
            warnings.append(f"parameter {fp.name} is at its bound ({value:.4g} {fp.spec.unit})")
        estimates.append(ParamEstimate(fp.name, fp.spec.unit, value, se, ci, at_bound))
        if fp.spec.unit == "N/m" and value < 0.0:
            warnings.append(f"parameter {fp.name} is a negative stiffness ({value:.4g} N/m): the model is "
                            "unstable in a closed loop without a positive stiffness elsewhere")
    for i in range(p):
        for j in range(i + 1, p):
            if abs(corr[i, j]) > CORRELATION_WARN:
                warnings.append(f"parameters {problem.free[i].name} and {problem.free[j].name} are strongly "
                                f"correlated (r = {corr[i, j]:+.3f})")
    if np.linalg.matrix_rank(jtj) < p:
        warnings.append("the Jacobian is rank-deficient: some parameters are not identifiable from these data")
    # Gaussian log-likelihood of the weighted residuals (unknown variance)
    loglik_term = n * np.log(max(cost, 1e-300) / n)
    return FitResult(model=problem.model, estimates=estimates, correlation=corr, warnings=warnings, cost=cost,
                     n_residuals=n, n_params=p, aic=float(loglik_term + 2 * p),
                     bic=float(loglik_term + p * np.log(n)), nfev=problem.n_evals, fit_time_s=fit_time_s,
                     seed=seed, autocorr_factor=float(factor))


def _lag1_autocorrelation(r: np.ndarray, problem: Problem) -> float:
    """Pooled lag-1 autocorrelation of the residuals within the test windows (diagnostic)."""
    from pzdrig.identify.uncertainty import lag1_autocorrelation, window_offsets

    return lag1_autocorrelation(r, window_offsets(problem.windows))
