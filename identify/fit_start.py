"""The start of a global fit: per-level fits of the constant-input sines (differential evolution on the
top level, then least squares level by level), or, when no record has a constant input, one
constant-parameter fit over every record with knots spread over the observed input range; and the
input lag's start, scanned on a grid once the input dependence is fitted.

``local_fit`` (scipy ``least_squares``, trf, in the unit box) and ``set_substep_reference`` (freezes
the kernels' sub-step count while fitting) serve every stage of ``identify.fitting.fit``.
"""

from __future__ import annotations

import numpy as np
from pzdrig.identify.models import DamperModel, Scales
from pzdrig.identify.preprocess import PreparedTest
from pzdrig.identify.problem import Problem, Window
from pzdrig.identify.windows import record_windows
from scipy.optimize import differential_evolution, least_squares

RANGE_KNOTS = 5  # knots over the observed input range when no record has a constant input
LAG_GRID_S = np.geomspace(2e-4, 0.3, 13)
RATE_TIE = 0.005  # relative error difference below which a higher rate limit (less limiting) wins
RATE_GRID_SPANS = np.array([1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1e3, 1e4])  # input spans per second
COARSE_RATE_HZ = 250.0
COARSE_CHUNKS = 2
START_CHUNKS = 4


def local_fit(problem: Problem, z0: np.ndarray, max_nfev: int = 200) -> tuple[np.ndarray, float]:
    """Bounded trust-region least squares from the unit-box start z0 (at most ``max_nfev`` evaluations):
    (solution in the unit box, cost = sum of squared residuals)."""
    if len(z0) == 0:
        return z0, problem.cost(z0)
    res = least_squares(problem.residuals, np.clip(z0, 0.0, 1.0), jac=problem.jacobian, bounds=(0.0, 1.0),
                        method="trf", x_scale=1.0, max_nfev=max_nfev, ftol=1e-8, xtol=1e-8, gtol=1e-8)
    return res.x, float(2 * res.cost)


def global_search(problem: Problem, seed: int, popsize: int, maxiter: int, z0: np.ndarray) -> np.ndarray:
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


def fit_level(name: str, tests: list[PreparedTest], scales: Scales, fixed: dict | None, lag: float,
              starts: list[dict[str, float]], seed: int, de: bool, popsize: int, maxiter: int,
              points_per_cycle: int, max_chunks: int = START_CHUNKS) -> tuple[dict[str, float], float]:
    """Constant-parameter fit on ``tests`` (one level's sines, or every record: at most ``max_chunks``
    chunks of each step or random record, a start needs no more); (values, cost)."""
    model = DamperModel.create(name, scales, [tests[0].level], dependence={}, fixed=fixed, input_lag_s=lag)
    candidates = [model.values] + starts
    if de:
        coarse = Problem(model, record_windows(tests, points_per_cycle=max(40, points_per_cycle // 3),
                                               eval_cycles=1, max_rate_hz=COARSE_RATE_HZ,
                                               max_chunks=COARSE_CHUNKS))
        set_substep_reference(model, model.values)
        z0 = coarse.unit_of(model.values)
        candidates.append(coarse.values(global_search(coarse, seed, popsize, maxiter, z0)))
    problem = Problem(model, record_windows(tests, points_per_cycle=points_per_cycle, max_chunks=max_chunks))
    best: tuple[dict[str, float], float] | None = None
    for start in candidates:
        set_substep_reference(model, start)
        z, cost = local_fit(problem, problem.unit_of(start), max_nfev=60)
        if best is None or cost < best[1]:
            best = (problem.values(z), cost)
    assert best is not None
    return best


def range_knots(tests: list[PreparedTest], count: int = RANGE_KNOTS) -> list[float]:
    """``count`` levels spread evenly over the records' input range (min..max), rounded to 4 digits."""
    lo = min(float(np.min(t.input_u)) for t in tests)
    hi = max(float(np.max(t.input_u)) for t in tests)
    if hi <= lo:
        return [lo]
    return sorted({float(f"{u:.4g}") for u in np.linspace(lo, hi, count)})


def global_start(model: DamperModel, per_level: dict[float, dict[str, float]]) -> dict[str, float]:
    """Start values of the input-dependent fit from the per-level fits: the median of a constant
    parameter, the per-level series interpolated (piecewise) or polynomial-fitted at each knot."""
    start: dict[str, float] = {}
    levels = sorted(per_level)
    for p in model.free_params():
        series = np.array([per_level[u][p.base] for u in levels])
        if p.knot is None:
            start[p.name] = float(np.median(series))
        elif model.dependence[p.base] == "piecewise" or len(levels) == 1:
            start[p.name] = float(np.interp(p.knot, levels, series))
        else:
            deg = min(len(levels) - 1, len(model.knots_of(p.base)) - 1)
            coef = np.polyfit(levels, series, deg)
            start[p.name] = float(np.clip(np.polyval(coef, p.knot), p.spec.lo, p.spec.hi))
    return start


def varying_cost(model: DamperModel, windows: list[Window], values: dict[str, float], **dynamics: float) -> float:
    """Weighted squared residuals of the windows whose input changes at the fit ``values``, with the
    input dynamics (``input_lag_s``, ``input_rate_limit_per_s``) given in ``dynamics`` overriding theirs."""
    from dataclasses import replace

    lag, rate = model.input_dynamics(values)
    settings = {"input_lag_s": lag, "input_rate_limit_per_s": rate, **dynamics}
    varying = [w for w in windows if w.input_range[1] > w.input_range[0]]
    problem = Problem(replace(model, free_inputs=(), **settings), varying)
    return problem.cost(problem.unit_of(values)) if varying else 0.0


def scan_dynamics(model: DamperModel, windows: list[Window], values: dict[str, float], span: float,
                  fit_lag: bool = True, lag_s: float = 0.0) -> dict[str, float]:
    """Starts of the input dynamics for the joint fit, the other parameters at ``values``: the lag of
    ``LAG_GRID_S`` with the least error on the varying-input windows (no rate limit), then the rate limit
    of ``RATE_GRID_SPANS`` x ``span`` per second (a limit far above the data's rates: none), then the lag
    again at that rate (the costs can have side minima; a rate limit above the data's rates has no
    gradient, so least squares alone would not find it). ``fit_lag`` False: the lag stays ``lag_s``."""
    def best(name: str, grid: np.ndarray, **fixed: float) -> float:
        costs = [varying_cost(model, windows, values, **{**fixed, name: float(g)}) for g in grid]
        return float(grid[int(np.argmin(costs))])

    none = float(RATE_GRID_SPANS[-1] * span)
    lag = best("input_lag_s", LAG_GRID_S, input_rate_limit_per_s=0.0) if fit_lag else lag_s
    rates = RATE_GRID_SPANS * span
    costs = [varying_cost(model, windows, values, input_lag_s=lag, input_rate_limit_per_s=float(r)) for r in rates]
    # the largest rate within RATE_TIE of the least error: a limit the data do not reach is none
    rate = float(max(r for r, c in zip(rates, costs, strict=True) if c <= (1.0 + RATE_TIE) * min(costs)))
    if rate < none and fit_lag:
        lag = best("input_lag_s", LAG_GRID_S, input_rate_limit_per_s=rate)
    return {"input_lag_s": lag, "input_rate_limit_per_s": rate} if fit_lag else {"input_rate_limit_per_s": rate}
