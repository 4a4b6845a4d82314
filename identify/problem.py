"""The least-squares problem of one fit: model + decimated fitting windows -> weighted residuals.

Fit variables are the free parameters mapped to [0, 1] (linear or log between the bounds), so every
optimiser sees the same well-scaled box. Residuals of each test are weighted by
1 / (max|F| * sqrt(n)), so the cost is the sum over tests of (RMSE / max|F|)^2: a 0 A test counts as
much as a 1 A test, as in the one-cycle metric.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pzdrig.identify import kernels
from pzdrig.identify.models import DamperModel, FreeParam
from pzdrig.identify.preprocess import PreparedTest


@dataclass
class Window:
    """Decimated samples of one test: simulate all, compare where ``mask`` is True."""

    test_index: int
    level: float
    time_s: np.ndarray
    displacement_m: np.ndarray
    velocity_m_s: np.ndarray
    input_u: np.ndarray
    force_n: np.ndarray
    mask: np.ndarray
    weight: float
    n_prefix: int = 0  # leading samples of the history before the warm-up (coarse steps, not scored)
    u_lo: float | None = None  # range of the input over the window (None: the level): which knots touch it
    u_hi: float | None = None

    @property
    def input_range(self) -> tuple[float, float]:
        lo = self.level if self.u_lo is None else self.u_lo
        return lo, self.level if self.u_hi is None else self.u_hi


PREFIX_POINTS_PER_CYCLE = 20  # resolution of the record before the warm-up cycle (simulated, not scored)


def build_windows(tests: list[PreparedTest], points_per_cycle: int = 200, eval_cycles: int = 2,
                  warmup_cycles: int = 1) -> list[Window]:
    """The last ``eval_cycles`` steady cycles of each test (+ warm-up before them), decimated.

    Each window is simulated from the record's first sample, as ``validation.predict`` does, so that
    the fit sees the same history as the prediction (a Spencer y branch relaxes over (c0 + c1)/k0,
    tens of seconds, and would otherwise remember the window's initial y = x): the part before the
    warm-up cycles at ``PREFIX_POINTS_PER_CYCLE`` points per cycle (the kernels sub-step inside a step),
    the warm-up and scored cycles at ``points_per_cycle`` (``kernels.simulate_window``: the prefix with
    a looser sub-step criterion)."""
    windows = []
    for index, test in enumerate(tests):
        eval_ks = test.steady[-eval_cycles:]
        k0 = max(0, eval_ks[0] - warmup_cycles)
        i0 = int(test.cycle_starts[k0])
        i_eval = int(test.cycle_starts[eval_ks[0]])
        i1 = int(test.cycle_starts[eval_ks[-1] + 1])
        per_cycle = (i1 - i_eval) / len(eval_ks)
        dec = max(1, int(round(per_cycle / points_per_cycle)))
        prefix_dec = max(dec, int(round(per_cycle / PREFIX_POINTS_PER_CYCLE)))
        prefix = np.arange(0, i0, prefix_dec)
        idx = np.concatenate([prefix, np.arange(i0, i1, dec)])
        mask = idx >= i_eval
        f = test.force_n[idx]
        scale = max(float(np.max(np.abs(f[mask]))), 1e-9)
        windows.append(Window(index, test.level, test.time_s[idx].copy(), test.displacement_m[idx].copy(),
                              test.velocity_m_s[idx].copy(), test.input_u[idx].copy(), f.copy(), mask,
                              1.0 / (scale * np.sqrt(mask.sum())), len(prefix)))
    return windows


def to_unit(p: FreeParam, value: float) -> float:
    s = p.spec
    if s.log:
        return float(np.log(value / s.lo) / np.log(s.hi / s.lo))
    return float((value - s.lo) / (s.hi - s.lo))


def from_unit(p: FreeParam, z: float) -> float:
    s = p.spec
    if s.log:
        return float(s.lo * (s.hi / s.lo) ** z)
    return float(s.lo + z * (s.hi - s.lo))


def dvalue_dunit(p: FreeParam, z: float) -> float:
    s = p.spec
    if s.log:
        return from_unit(p, z) * float(np.log(s.hi / s.lo))
    return float(s.hi - s.lo)


class Problem:
    """Residuals and a structured finite-difference Jacobian for ``model`` on ``windows``; the model's
    free input dynamics (``DamperModel.free_inputs``: lag, rate limit) are fitted with its parameters."""

    def __init__(self, model: DamperModel, windows: list[Window]) -> None:
        self.model = model
        self.windows = windows
        self.free = model.free_params()
        self.dynamics = [p for p in self.free if p.name in getattr(model, "free_inputs", ())]
        self.n_evals = 0
        self._offsets = np.cumsum([0] + [int(w.mask.sum()) for w in windows])
        self._affects = [self._affected(p) for p in self.free]

    @property
    def n_residuals(self) -> int:
        return int(self._offsets[-1])

    def _affected(self, p: FreeParam) -> list[int]:
        if p in self.dynamics:  # the input dynamics matter only where the input changes
            return [i for i, w in enumerate(self.windows) if w.input_range[1] > w.input_range[0]]
        if p.knot is None or self.model.dependence.get(p.base) != "piecewise":
            return list(range(len(self.windows)))
        knots = self.model.knots_of(p.base)
        j = knots.index(p.knot)
        lo = knots[j - 1] if j > 0 else -np.inf
        hi = knots[j + 1] if j + 1 < len(knots) else np.inf
        return [i for i, w in enumerate(self.windows) if w.input_range[1] > lo and w.input_range[0] < hi]

    def model_coeffs(self, values: dict[str, float]) -> np.ndarray:
        """The kernel coefficients for fit values (model parameters and free input dynamics)."""
        return self.model.coeffs(values)

    def apply(self, z: np.ndarray) -> None:
        """Store the fit values ``z`` in the model (also its input dynamics attributes)."""
        self.model.values = self.values(z)
        if self.dynamics:
            self.model.input_lag_s, self.model.input_rate_limit_per_s = self.model.input_dynamics()

    def values(self, z: np.ndarray) -> dict[str, float]:
        return {p.name: from_unit(p, float(zi)) for p, zi in zip(self.free, z, strict=True)}

    def unit_of(self, values: dict[str, float]) -> np.ndarray:
        """Unit-box point of ``values``; free input dynamics missing from it come from the model's
        attributes (0, none: the lag's lower, the rate limit's upper bound)."""
        def value(p: FreeParam) -> float:
            if p.name in values:
                return values[p.name]
            current = float(getattr(self.model, p.name, 0.0))
            return current if current > 0 else (p.spec.lo if p.name == "input_lag_s" else p.spec.hi)

        return np.clip(np.array([to_unit(p, value(p)) for p in self.free]), 0.0, 1.0)

    def simulate_window(self, coeffs: np.ndarray, w: Window) -> np.ndarray:
        """The model force over the window; NaN where a trial parameter set breaks the kernel (a
        vanishing damping sum divides by zero), which ``window_residual`` counts as a large misfit."""
        out = np.empty_like(w.time_s)
        self.n_evals += 1
        try:
            kernels.simulate_window(coeffs, w.time_s, w.displacement_m, w.velocity_m_s, w.input_u, w.n_prefix, out)
        except ZeroDivisionError:
            out[:] = np.nan
        return out

    def window_residual(self, coeffs: np.ndarray, i: int) -> np.ndarray:
        """Weighted residual of window i; a diverged simulation (non-finite) counts as a large misfit."""
        w = self.windows[i]
        r = (self.simulate_window(coeffs, w)[w.mask] - w.force_n[w.mask]) * w.weight
        if not np.all(np.isfinite(r)):
            r = np.nan_to_num(r, nan=1.0, posinf=1.0, neginf=-1.0)
        return r

    def residuals(self, z: np.ndarray) -> np.ndarray:
        coeffs = self.model_coeffs(self.values(z))
        return np.concatenate([self.window_residual(coeffs, i) for i in range(len(self.windows))])

    def cost(self, z: np.ndarray) -> float:
        r = self.residuals(z)
        return float(r @ r)

    def jacobian(self, z: np.ndarray, step: float = 1e-6) -> np.ndarray:
        """Forward differences; a knot of a piecewise parameter only re-simulates the tests it touches."""
        z = np.asarray(z, float)
        base_coeffs = self.model_coeffs(self.values(z))
        base = [self.window_residual(base_coeffs, i) for i in range(len(self.windows))]
        jac = np.zeros((self.n_residuals, len(z)))
        for j, affected in enumerate(self._affects):
            h = step if z[j] + step <= 1.0 else -step
            zj = z.copy()
            zj[j] += h
            coeffs = self.model_coeffs(self.values(zj))
            for i in affected:
                a, b = self._offsets[i], self._offsets[i + 1]
                jac[a:b, j] = (self.window_residual(coeffs, i) - base[i]) / h
        return jac
