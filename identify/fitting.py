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
from pzdrig.identify.models import DamperModel, Scales
from pzdrig.identify.preprocess import PreparedTest
from pzdrig.identify.problem import Problem, build_windows, dvalue_dunit, from_unit
from scipy.optimize import differential_evolution, least_squares
from threadpoolctl import threadpool_limits

if TYPE_CHECKING:
    from pzdrig.identify.input_lag import InputLagFit

CORRELATION_WARN = 0.95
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


def local_fit(problem: Problem, z0: np.ndarray, max_nfev: int = 200) -> tuple[np.ndarray, float]:
    """Bounded trust-region least squares from the unit-box start z0 (at most ``max_nfev`` evaluations):
    (solution in the unit box, cost = sum of squared residuals)."""
    if len(z0) == 0:
        return z0, problem.cost(z0)
    res = least_squares(problem.residuals, np.clip(z0, 0.0, 1.0), jac=problem.jacobian, bounds=(0.0, 1.0),
                        method="trf", x_scale=1.0, max_nfev=max_nfev, ftol=1e-8, xtol=1e-8, gtol=1e-8)
    return res.x, float(2 * res.cost)


def _global_search(problem: Problem, seed: int, popsize: int, maxiter: int, z0: np.ndarray) -> np.ndarray:
    res = differential_evolution(problem.cost, [(0.0, 1.0)] * len(z0), seed=seed, popsize=popsize,
                                 maxiter=maxiter, tol=1e-8, polish=False, init="sobol", x0=z0,
                                 mutation=(0.5, 1.0), recombination=0.9)
    return res.x


def set_substep_reference(model: DamperModel, values: dict[str, float]) -> None:
    """Freeze the sub-step count while fitting at 1.5x the current rate (keeps residuals smooth)."""
    model.substep_rate_ref = 0.0
    trial = model.with_values({**model.values, **values})
    rates = []
    for u in model.levels:
        if model.name in ("spencer", "spencer-scaled"):
            get = trial.base_value
            # spencer-scaled: the rate at X = x_ref, V = v_ref; the kernel scales it to each motion
            rates.append((get("k0", u) + get("alpha", u) * get("A", u)) / (get("c0", u) + get("c1", u)))
        elif model.name == "bouc-wen" and trial.base_value("n", u) != 2.0:
            rates.append(trial.base_value("A", u))
    model.substep_rate_ref = 1.5 * max(rates) if rates else 0.0


def _fit_level(name: str, tests: list[PreparedTest], scales: Scales, fixed: dict | None, lag: float,
               starts: list[dict[str, float]], seed: int, de: bool, popsize: int, maxiter: int,
               points_per_cycle: int) -> tuple[dict[str, float], float]:
    """Constant-parameter fit on one level's tests; returns (values, cost)."""
    model = DamperModel.create(name, scales, [tests[0].level], dependence={}, fixed=fixed, input_lag_s=lag)
    candidates = [model.values] + starts
    if de:
        coarse = Problem(model, build_windows(tests, points_per_cycle=max(40, points_per_cycle // 3),
                                              eval_cycles=1))
        set_substep_reference(model, model.values)
        z0 = coarse.unit_of(model.values)
        candidates.append(coarse.values(_global_search(coarse, seed, popsize, maxiter, z0)))
    problem = Problem(model, build_windows(tests, points_per_cycle=points_per_cycle))
    best: tuple[dict[str, float], float] | None = None
    for start in candidates:
        set_substep_reference(model, start)
        z, cost = local_fit(problem, problem.unit_of(start), max_nfev=60)
        if best is None or cost < best[1]:
            best = (problem.values(z), cost)
    assert best is not None
    return best


def fit(model_name: str, tests: list[PreparedTest], seed: int = 0, dependence: dict[str, str] | None = None,
        fixed: dict[str, float] | None = None, input_lag_s: float | None = None, de_popsize: int = 8,
        de_maxiter: int = 40, points_per_cycle: int = 200,
        progress: Callable[[float, str], None] | None = None) -> FitResult:
    """Fit ``model_name`` per level (DE on the top level, then least squares level by level, each
    started from its neighbour), then one global model across all levels (least squares).

    Tests whose input varies within the record (``PreparedTest.input_varies``) are kept out of that fit;
    when there are any and ``input_lag_s`` is None, the input lag is identified from them afterwards
    (``identify.input_lag``; ``FitResult.input_lag``). A given ``input_lag_s`` is used as it is (None and
    no varying-input test: 0, i.e. no lag).

    BLAS runs single-threaded during the fit: the Jacobians are a few thousand x tens, where a thread
    pool costs more than it gains (an SVD took 20..130 ms instead of < 1 ms on 2 cores; same result)."""
    constant = [t for t in tests if not t.input_varies]
    varying = [t for t in tests if t.input_varies]
    if not constant:
        raise ValueError("every test's input varies within its record: the model needs constant-input tests "
                         f"(levels) to fit its parameters; tests: {[t.name for t in tests]}")
    with threadpool_limits(limits=1, user_api="blas"):
        result = _fit(model_name, constant, seed, dependence, fixed, input_lag_s or 0.0, de_popsize, de_maxiter,
                      points_per_cycle, progress)
        if varying and input_lag_s is None:
            from pzdrig.identify.input_lag import fit_input_lag

            lag = fit_input_lag(result.model, varying)
            if lag is None:
                result.warnings.append(f"input lag: not identified by the varying-input tests "
                                       f"{[t.name for t in varying]} (the force error changes < 2 % with it)")
            else:
                result.model.input_lag_s = lag.tau_s
                result.input_lag = lag
                if lag.at_bound:
                    result.warnings.append(f"input lag: {lag.tau_s:.4g} s is at a bound of its search range")
        return result


def _fit(model_name: str, tests: list[PreparedTest], seed: int, dependence: dict[str, str] | None,
         fixed: dict[str, float] | None, input_lag_s: float, de_popsize: int, de_maxiter: int,
         points_per_cycle: int, progress: Callable[[float, str], None] | None) -> FitResult:
    started = time.perf_counter()
    report = progress or (lambda _f, _m: None)
    scales = data_scales(tests)
    levels = sorted({t.level for t in tests})
    by_level = {u: [t for t in tests if t.level == u] for u in levels}
    per_level: dict[float, dict[str, float]] = {}
    previous: list[dict[str, float]] = []
    order = levels[::-1]
    for i, u in enumerate(order):
        report(0.8 * i / len(order), f"{model_name}: fitting level u={u:g}")
        values, _cost = _fit_level(model_name, by_level[u], scales, fixed, input_lag_s, previous, seed + i,
                                   de=(i == 0), popsize=de_popsize, maxiter=de_maxiter,
                                   points_per_cycle=points_per_cycle)
        per_level[u] = values
        previous = [values]
    report(0.8, f"{model_name}: global fit over {len(levels)} levels")
    model = DamperModel.create(model_name, scales, levels, dependence=dependence, fixed=fixed,
                               input_lag_s=input_lag_s)
    problem = Problem(model, build_windows(tests, points_per_cycle=points_per_cycle))
    start = global_start(model, per_level)
    set_substep_reference(model, start)
    z, cost = local_fit(problem, problem.unit_of(start))
    values = problem.values(z)
    set_substep_reference(model, values)
    z, cost = local_fit(problem, z, max_nfev=30)
    model.values = problem.values(z)
    result = summarise(problem, z, seed, time.perf_counter() - started)
    result.per_level = {u: dict(v) for u, v in per_level.items()}
    result.tests = [t.name for t in tests]
    model.substep_rate_ref = 0.0
    report(1.0, f"{model_name}: done")
    return result


def global_start(model: DamperModel, per_level: dict[float, dict[str, float]]) -> dict[str, float]:
    """Start values of the input-dependent fit from the per-level fits: the median of a constant
    parameter, the per-level series interpolated (piecewise) or polynomial-fitted at each knot."""
    start: dict[str, float] = {}
    levels = sorted(per_level)
    for p in model.free_params():
        series = np.array([per_level[u][p.base] for u in levels])
        if p.knot is None:
            start[p.name] = float(np.median(series))
        elif model.dependence[p.base] == "piecewise":
            start[p.name] = float(np.interp(p.knot, levels, series))
        else:
            deg = min(len(levels) - 1, len(model.knots_of(p.base)) - 1)
            coef = np.polyfit(levels, series, deg)
            start[p.name] = float(np.clip(np.polyval(coef, p.knot), p.spec.lo, p.spec.hi))
    return start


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
