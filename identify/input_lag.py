"""The input lag: the first-order time constant tau (s) between the control input u and the damper's
response (the kernels filter u by tau before the parameters see it, `identify.kernels.step`).

Constant-input tests cannot identify tau: with u constant the model's force does not depend on it. A
record whose input changes while the damper moves (steps, a square wave, a random input; the input
column of the file carries it per sample) can. ``identify.fitting.fit`` fits tau with every other
parameter over all records; ``lag_from_fit`` turns that estimate (standard error and 95 % interval
from the fit's AR(p) sandwich covariance) into an ``InputLagFit`` and checks that the varying-input
records identify it (their error falls by at least ``MIN_GAIN`` against no lag).

``lag_implied_by``: the lag another force (e.g. a simulator's noise-free truth) implies for a fitted
model, by the same windows and weights, tau alone searched in log tau over ``TAU_BOUNDS_S``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from pzdrig.identify.fit_start import varying_cost
from pzdrig.identify.models import DamperModel
from pzdrig.identify.preprocess import PreparedTest
from scipy.optimize import minimize_scalar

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


def lag_implied_by(model: DamperModel, tests: list[PreparedTest], forces: list[np.ndarray]) -> InputLagFit | None:
    """The lag that other forces for the same records imply for ``model`` (e.g. a simulator's noise-free
    truth, one array per test), by the fit's own estimator: the varying-input ``tests`` with their force
    replaced by the matching entry of ``forces``, cut into the fit's windows (``identify.windows``) and
    weighted as there, tau minimising their error with every other parameter of ``model`` fixed (grid in
    log tau, then Brent). None when it changes the error by less than MIN_GAIN. Only ``tau_s``,
    ``cost``, ``cost_without_lag`` and ``tests`` are filled (no interval: the forces are not data)."""
    from pzdrig.identify.windows import record_windows

    swapped = [replace(t, force_n=np.asarray(f, float)) for t, f in zip(tests, forces, strict=True)
               if t.input_varies]
    windows = record_windows(swapped)
    lo, hi = np.log(TAU_BOUNDS_S[0]), np.log(TAU_BOUNDS_S[1])

    def cost(log_tau: float) -> float:
        return varying_cost(model, windows, model.values, input_lag_s=float(np.exp(log_tau)))

    grid = np.linspace(lo, hi, 13)
    costs = [cost(g) for g in grid]
    i = int(np.argmin(costs))
    best = minimize_scalar(cost, bounds=(grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]), method="bounded",
                           options={"xatol": 1e-4})
    log_tau, c_best = (float(best.x), float(best.fun)) if best.fun <= costs[i] else (float(grid[i]), costs[i])
    c_zero = varying_cost(model, windows, model.values, input_lag_s=0.0)
    if c_best > (1.0 - MIN_GAIN) * c_zero:
        return None
    tau = float(np.exp(log_tau))
    return InputLagFit(tau_s=tau, stderr_s=float("nan"), ci95_s=(tau, tau), cost=c_best, cost_without_lag=c_zero,
                       rmse_over_max=float(np.sqrt(c_best / len(swapped))), tests=[t.name for t in swapped])


RATE_NONE_FRACTION = 0.5  # a fitted rate limit above this fraction of its upper bound: none


def _set_input(model: DamperModel, name: str, value: float) -> None:
    model.values[name] = value
    setattr(model, name, value)


def input_dynamics_from_fit(result: FitResult, problem: Problem, tests: list[PreparedTest]) -> None:
    """Check the fitted input dynamics against the varying-input records: the rate limit is dropped (0,
    none) when it sits near its upper bound or lowers their error by less than MIN_GAIN; the lag, when
    fitted, gives ``result.input_lag`` (estimate, standard error and 95 % interval of the joint fit), or,
    when their error falls by less than MIN_GAIN against no lag AND its 95 % interval reaches 0 (a short
    lag on slow switching changes few samples, yet the data may still pin it), a warning and a lag of 0."""
    model = result.model
    names = [t.name for t in tests if t.input_varies]
    by_name = {e.name: e for e in result.estimates}
    rate = by_name.get("input_rate_limit_per_s")
    if rate is not None:
        c_rate = varying_cost(model, problem.windows, model.values)
        c_free = varying_cost(model, problem.windows, model.values, input_rate_limit_per_s=0.0)
        spec = next(p.spec for p in problem.free if p.name == rate.name)
        if rate.value > RATE_NONE_FRACTION * spec.hi or c_rate > (1.0 - MIN_GAIN) * c_free:
            _set_input(model, rate.name, 0.0)
            result.warnings[:] = [w for w in result.warnings if not w.startswith(f"parameter {rate.name} ")]
            result.warnings.append(f"input rate limit: none identified (fitted {rate.value:.4g} /s; the "
                                   f"varying-input records' error changes {100 * (1 - c_rate / c_free):+.1f} % "
                                   f"with it): set to 0 (none)")
    est = by_name.get("input_lag_s")
    if est is None:
        return
    c_fit = varying_cost(model, problem.windows, model.values)
    c_zero = varying_cost(model, problem.windows, model.values, input_lag_s=0.0)
    separated = bool(np.isfinite(est.ci95[0]) and est.ci95[0] > 0.0 and not est.at_bound)
    if c_fit > (1.0 - MIN_GAIN) * c_zero and not separated:
        result.warnings.append(f"input lag: not identified by the varying-input tests {names} (the force error "
                               f"changes < {100 * MIN_GAIN:.0f} % with it and its 95 % interval reaches 0; "
                               f"fitted {est.value:.3g} s, set to 0)")
        _set_input(model, est.name, 0.0)
        return
    result.input_lag = InputLagFit(tau_s=est.value, stderr_s=est.stderr, ci95_s=tuple(est.ci95), cost=c_fit,
                                   cost_without_lag=c_zero, rmse_over_max=float(np.sqrt(c_fit / max(len(names), 1))),
                                   tests=names, at_bound=est.at_bound)
    if est.at_bound:
        result.warnings.append(f"input lag: {est.value:.4g} s is at a bound of its search range")
