"""Part 2 of bench/identify.py: pzdrig's local least-squares fit against a plain baseline, the same problem
solved with the model ODE integrated by scipy solve_ivp (RK45, rtol 1e-6) and scipy's 2-point
least_squares (see bench/identify.py for the protocol and the verdict).

Imported by bench/identify.py after it has put the project root first on sys.path (and, for
``--baseline-only``, set OPENBLAS_NUM_THREADS before numpy loads).
"""

from __future__ import annotations

import os
import time

import numpy as np
from identify_common import KEY, MANIFEST
from pzdrig.identify.dataset import load_manifest
from pzdrig.identify.fitting import data_scales, fit, global_start
from pzdrig.identify.jobs import prepare_dataset
from pzdrig.identify.models import DamperModel
from pzdrig.identify.problem import Problem, build_windows
from pzdrig.identify.validation import evaluate
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

BASELINE_SPEEDUP_GOAL = 20.0
ERROR_TOLERANCE = 0.01  # "equal or better error": pzdrig's error at most 1 % (relative) above the baseline's


def _clock() -> tuple[float, float]:
    """(wall, CPU) time of this process in s; CPU time counts every thread (BLAS threads included)."""
    return time.perf_counter(), time.process_time()


def _baseline_force(model: DamperModel, values: dict, t: np.ndarray, x: np.ndarray, v: np.ndarray,
                    u: float) -> np.ndarray:
    """The model force over one window, its ODE integrated by solve_ivp (RK45, rtol 1e-6, atol 1e-9)."""
    get = {s.name: model.with_values(values).base_value(s.name, u) for s in model.specs}

    def xv(tt):
        return np.interp(tt, t, x), np.interp(tt, t, v)

    big_a, g, n = get["A"], get["gamma_frac"], get["n"]
    beta, gamma = (1 - g) * big_a, g * big_a

    def zdot(z, rel_v):
        return rel_v * big_a - gamma * abs(rel_v) * z * abs(z) ** (n - 1) - beta * rel_v * abs(z) ** n

    if model.name == "bouc-wen":
        sol = solve_ivp(lambda tt, s: [zdot(s[0], xv(tt)[1])], (t[0], t[-1]), [0.0], t_eval=t, rtol=1e-6,
                        atol=1e-9, method="RK45")
        z = sol.y[0]
        return get["c0"] * v + get["k0"] * x + get["alpha"] * z + get["f0"]
    c0, c1, k0, k1, alpha = get["c0"], get["c1"], get["k0"], get["k1"], get["alpha"]

    def rhs(tt, s):
        xx, vv = xv(tt)
        y, z = s
        ydot = (alpha * z + c0 * vv + k0 * (xx - y)) / (c0 + c1)
        return [ydot, zdot(z, vv - ydot)]

    sol = solve_ivp(rhs, (t[0], t[-1]), [x[0], 0.0], t_eval=t, rtol=1e-6, atol=1e-9, method="RK45")
    y, z = sol.y
    ydot = (alpha * z + c0 * v + k0 * (x - y)) / (c0 + c1)
    return c1 * ydot + k1 * x + get["f0"]


def _baseline_fit(model: DamperModel, ours: Problem, z0: np.ndarray, max_nfev: int, diff_step: float):
    """scipy least_squares (trf, 2-point Jacobian) on the same windows, weights, unit box and start."""
    calls = [0]

    def resid(z):
        vals = ours.values(z)
        r = []
        for w in ours.windows:
            calls[0] += 1
            f = _baseline_force(model, vals, w.time_s, w.displacement_m, w.velocity_m_s, w.level)
            r.append((f[w.mask] - w.force_n[w.mask]) * w.weight)
        return np.nan_to_num(np.concatenate(r), nan=1.0, posinf=1.0, neginf=-1.0)

    wall0, cpu0 = _clock()
    res = least_squares(resid, z0, bounds=(0, 1), method="trf", max_nfev=max_nfev, ftol=1e-8, xtol=1e-8,
                        gtol=1e-8, diff_step=diff_step)
    wall1, cpu1 = _clock()
    return res, wall1 - wall0, cpu1 - cpu0, calls[0]


def _pzdrig_fit(model: DamperModel, ours: Problem, start: dict, z0: np.ndarray, max_nfev: int, repeats: int):
    """pzdrig's own local fit (identify.fitting.local_fit), ``repeats`` times: (z, walls, cpus, sims)."""
    from pzdrig.identify.fitting import local_fit, set_substep_reference

    walls, cpus = [], []
    z = z0
    for _ in range(repeats):
        ours.n_evals = 0
        wall0, cpu0 = _clock()
        set_substep_reference(model, start)
        z, _ = local_fit(ours, z0, max_nfev=max_nfev)
        wall1, cpu1 = _clock()
        walls.append(wall1 - wall0)
        cpus.append(cpu1 - cpu0)
    return z, np.array(walls), np.array(cpus), ours.n_evals


def baseline(max_nfev: int, levels: tuple[float, ...] = (0.0, 1.0), repeats: int = 7,
             diff_step: float = 1e-6) -> dict:
    """pzdrig's local least-squares fit against the plain baseline on the same problem; both timed in
    wall and CPU time, pzdrig ``repeats`` times (min, median); both scored alike."""
    tests = [t for t in prepare_dataset(load_manifest(MANIFEST)) if t.level in levels]
    blas = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    out: dict = {"tests": len(tests), "levels": list(levels), "max_nfev": max_nfev, "pzdrig_repeats": repeats,
                 "openblas_num_threads": blas, "error_tolerance": ERROR_TOLERANCE,
                 "speedup_goal": BASELINE_SPEEDUP_GOAL}
    print(f"== baseline (solve_ivp RK45 rtol 1e-6 + least_squares trf 2-point, diff_step {diff_step:g}) vs "
          f"pzdrig, {len(tests)} tests at input {', '.join(f'{u:g}' for u in levels)}; max_nfev {max_nfev}; "
          f"OPENBLAS_NUM_THREADS={blas}")
    for name in ("bouc-wen", "spencer"):
        model = DamperModel.create(name, data_scales(tests), list(levels))
        ours = Problem(model, build_windows(tests))
        per_level = fit(name, tests, seed=0, de_maxiter=5).per_level
        start = global_start(model, per_level)  # the same start for both (a rough DE + local fit per level)
        start = {p.name: start[p.name] * (1.15 if p.spec.log else 1.0) for p in model.free_params()}
        z0 = ours.unit_of(start)
        z_o, walls, cpus, sims_o = _pzdrig_fit(model, ours, start, z0, max_nfev, repeats)
        res_b, wall_b, cpu_b, sims_b = _baseline_fit(model, ours, z0, max_nfev, diff_step)
        # the baseline's parameters under pzdrig's kernel (its frozen sub-step rate as in pzdrig's fit)
        from pzdrig.identify.fitting import set_substep_reference

        set_substep_reference(model, start)
        obj_o, obj_b_ref, obj_b = ours.cost(z_o), ours.cost(res_b.x), float(2 * res_b.cost)
        model.substep_rate_ref = 0.0
        err_o = evaluate(model.with_values(ours.values(z_o)), tests)[1][KEY]
        err_b = evaluate(model.with_values(ours.values(res_b.x)), tests)[1][KEY]
        cpu_med, wall_med = float(np.median(cpus)), float(np.median(walls))
        speedup_cpu, speedup_wall = cpu_b / cpu_med, wall_b / wall_med
        error_ok = err_o <= err_b * (1 + ERROR_TOLERANCE) and obj_o <= obj_b * (1 + ERROR_TOLERANCE)
        passed = speedup_cpu >= BASELINE_SPEEDUP_GOAL and error_ok
        out[name] = {
            "n_params": len(z0), "baseline_cpu_s": cpu_b, "baseline_wall_s": wall_b,
            "baseline_nfev": int(res_b.nfev), "baseline_njev": int(res_b.njev or 0), "baseline_simulations": sims_b,
            "baseline_termination": res_b.message,
            "pzdrig_cpu_s_min": float(cpus.min()), "pzdrig_cpu_s_median": cpu_med,
            "pzdrig_wall_s_min": float(walls.min()), "pzdrig_wall_s_median": wall_med,
            "pzdrig_simulations": sims_o, "speedup_cpu": speedup_cpu, "speedup_wall": speedup_wall,
            "speedup_cpu_best": cpu_b / float(cpus.min()),
            "speedup_cpu_per_simulation": (cpu_b / sims_b) / (cpu_med / sims_o),
            "baseline_objective": obj_b, "baseline_objective_pzdrig_kernel": obj_b_ref, "pzdrig_objective": obj_o,
            "baseline_" + KEY: err_b, "pzdrig_" + KEY: err_o, "error_ok": bool(error_ok), "pass": bool(passed)}
        print(f"  {name} ({len(z0)} parameters)\n"
              f"    baseline: CPU {cpu_b:7.2f} s  wall {wall_b:7.2f} s  ({res_b.nfev} evals + {res_b.njev} Jacobians, "
              f"{sims_b} window simulations; stopped: {res_b.message})\n"
              f"    pzdrig:   CPU min {cpus.min():.4f} median {cpu_med:.4f} s  wall min {walls.min():.4f} median "
              f"{wall_med:.4f} s  ({repeats} runs, {sims_o} window simulations each)\n"
              f"    speed-up: CPU x{speedup_cpu:.0f} (x{cpu_b / cpus.min():.0f} on the fastest run), wall x{speedup_wall:.0f}; "
              f"CPU per window simulation {1e3 * cpu_b / sims_b:.1f} ms vs {1e3 * cpu_med / sims_o:.3f} ms "
              f"(x{(cpu_b / sims_b) / (cpu_med / sims_o):.0f})\n"
              f"    objective: pzdrig {obj_o:.5f}  baseline {obj_b:.5f} (its own solve_ivp; {obj_b_ref:.5f} "
              f"under pzdrig's kernel)\n"
              f"    one-cycle RMSE/max|F| (full rate, same scoring): pzdrig {err_o:.4f}  baseline {err_b:.4f}\n"
              f"    verdict: {'PASS' if passed else 'FAIL'} (CPU speed-up {speedup_cpu:.0f} "
              f"{'>=' if speedup_cpu >= BASELINE_SPEEDUP_GOAL else '<'} {BASELINE_SPEEDUP_GOAL:g}; error and objective "
              f"{'within' if error_ok else 'NOT within'} +{100 * ERROR_TOLERANCE:g} % of the baseline's)")
    return out

