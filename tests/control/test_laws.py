"""Closed-form comfort and wheel-force solutions against generic LP/QP solvers (scipy.optimize)."""

from __future__ import annotations

import numpy as np
import pytest
from pzdrig.control.laws import comfort_forces, force_box, requested_damping, wheel_forces
from scipy.optimize import linprog, lsq_linear, minimize

N_CASES = 1000
C_MIN, C_MAX = 750.0, 45000.0


def _case(rng: np.random.Generator, n: int):
    v = rng.normal(0.0, 0.3, n)
    v[rng.random(n) < 0.05] = 0.0  # legs at rest: degenerate box
    d = rng.normal(1e-3, 1e-3, n)
    a_o = rng.normal(0.0, 3.0)
    s = rng.normal(0.0, 3000.0, n)
    lo, hi = np.empty(n), np.empty(n)
    force_box(v, C_MIN, C_MAX, lo, hi)
    return v, d, a_o, s, lo, hi


def _lp_min_abs(a_o: float, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """min |a_o + d^T T| over the box as an LP in (T, t): min t, -t <= a_o + d^T T <= t."""
    n = d.size
    cost = np.r_[np.zeros(n), 1.0]
    a_ub = np.array([np.r_[d, -1.0], np.r_[-d, -1.0]])
    b_ub = np.array([-a_o, a_o])
    res = linprog(cost, A_ub=a_ub, b_ub=b_ub, bounds=[*zip(lo, hi, strict=True), (0, None)], method="highs")
    assert res.status == 0, res.message
    return float(res.fun)


@pytest.mark.parametrize("n", [2, 4])
def test_comfort_closed_form_matches_lp_and_min_norm_qp(n: int) -> None:
    rng = np.random.default_rng(20261212 + n)
    reachable = 0
    for _ in range(N_CASES):
        v, d, a_o, _s, lo, hi = _case(rng, n)
        t = np.empty(n)
        comfort_forces(a_o, d, lo, hi, t)
        assert np.all(t >= lo - 1e-9) and np.all(t <= hi + 1e-9), "solution leaves the box Ω(V)"
        best = _lp_min_abs(a_o, d, lo, hi)
        assert abs(a_o + d @ t) == pytest.approx(best, abs=1e-7 + 1e-7 * abs(a_o))
        if best < 1e-9:  # non-unique set: check the documented tie-break (minimum-norm force vector)
            reachable += 1
            scale = max(1.0, np.abs(np.r_[lo, hi]).max())  # solve in y = T / scale, well conditioned
            ds = d * scale / np.abs(d * scale).max()
            rhs = -a_o / np.abs(d * scale).max()
            qp = minimize(
                lambda y: y @ y,
                x0=np.zeros(n),
                jac=lambda y: 2 * y,
                constraints=[
                    {"type": "eq", "fun": lambda y, ds=ds, rhs=rhs: ds @ y - rhs, "jac": lambda y, ds=ds: ds}
                ],
                bounds=list(zip(lo / scale, hi / scale, strict=True)),
                method="SLSQP",
                options={"ftol": 1e-15, "maxiter": 1000},
            )
            assert qp.success, qp.message
            np.testing.assert_allclose(t / scale, qp.x, atol=1e-6)
    assert reachable > N_CASES // 10, "random cases should exercise the non-unique (a_K = 0 reachable) branch"


def test_wheel_force_closed_form_matches_bounded_least_squares() -> None:
    rng = np.random.default_rng(7)
    for _ in range(N_CASES):
        _v, _d, _a_o, s, lo, hi = _case(rng, 2)
        t = np.empty(2)
        wheel_forces(s, lo, hi, t)
        free = hi > lo
        ref = np.clip(-s, lo, hi)
        if free.any():
            res = lsq_linear(np.eye(int(free.sum())), -s[free], bounds=(lo[free], hi[free]), method="bvls")
            ref[free] = res.x
        np.testing.assert_allclose(t, ref, atol=1e-6)
        assert np.linalg.norm(t + s) <= np.linalg.norm(np.clip(rng.uniform(lo, hi), lo, hi) + s) + 1e-9


def test_blend_requests_damping_inside_range_and_realises_the_blended_force() -> None:
    rng = np.random.default_rng(3)
    work = np.zeros((4, 2))
    for _ in range(200):
        v, d, _a_o, s, lo, hi = _case(rng, 2)
        alpha = rng.random()
        c = np.empty(2)
        requested_damping(1, np.array([alpha, 0.0, 0.0, 0.0]), C_MIN, C_MAX, v, s, d, v, v, work, c)
        assert np.all((c >= C_MIN) & (c <= C_MAX))
        tk, tn = np.empty(2), np.empty(2)
        comfort_forces(float(d @ s), d, lo, hi, tk)
        wheel_forces(s, lo, hi, tn)
        np.testing.assert_allclose(c * v, alpha * tk + (1 - alpha) * tn, rtol=1e-9, atol=1e-9)


def test_skyhook_on_off_switches_on_sign_of_body_and_relative_velocity() -> None:
    work = np.zeros((4, 2))
    c = np.empty(2)
    lp = np.array([1.0, 0.0, 5000.0, 5000.0])
    body_v = np.array([0.2, 0.2])
    v = np.array([-0.1, 0.1])  # leg 1: damper force c V pushes the body down, opposing body_v > 0
    requested_damping(2, lp, C_MIN, C_MAX, v, np.zeros(2), np.ones(2), body_v, np.zeros(2), work, c)
    assert c.tolist() == [C_MAX, C_MIN]
    requested_damping(3, lp, C_MIN, C_MAX, v, np.zeros(2), np.ones(2), body_v, np.zeros(2), work, c)
    assert c.tolist() == [pytest.approx(5000.0 * 0.2 / 0.1), C_MIN]
