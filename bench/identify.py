"""Identification benchmark: fit time and error per model on the shared real MR-damper data and on
the simulated-rig sample_logs, and the same fits by a plain baseline (scipy solve_ivp + least_squares).

Parts (each prints its figures; the last line is one JSON object with all of them):

1. real data (../shared/datasets/utfsm-mr-damper, 20 tests): global fit of every model on all tests
   (time, in-sample mean one-cycle RMSE/max|F|); held-out validation with the 0.25 Hz tests out
   (`auto` ranking); cross-validation leaving out each whole frequency and each whole amplitude for
   `spencer` and for the best `auto` model.
2. baseline: the same least-squares problem (same windows, weights, start, bounds, unit-box
   parametrisation, max_nfev, tolerances and forward-difference step) solved with the model ODE
   integrated by scipy solve_ivp (RK45, rtol 1e-6) and scipy's 2-point least_squares, on the 0 A and
   1 A tests (8 tests, 2 levels, input-dependent parameters). pzdrig's local fit runs ``--repeats``
   times (min and median), the baseline once; wall and CPU time (time.process_time: all threads of
   this process) for both. Headline: the CPU-time ratio (insensitive to other processes on the
   machine), the wall ratio next to it. Both fits are scored alike (one-cycle RMSE/max|F| on the
   full-rate data with pzdrig's kernel), and each fit's own least-squares objective is printed;
   verdict per model: CPU speed-up >= 20 and error and objective at most 1 % above the baseline's.
   This part runs with a single-threaded OpenBLAS on both sides (OPENBLAS_NUM_THREADS=1 unless the
   environment sets it; in the full run it is a sub-process): with the default thread pool the
   tiny SVDs of scipy's trf (2000 x 11 Jacobians) cost 10-20 ms each on this shared 2-core machine.
3. sample_logs (simulated PZD): c_eq(U) of the identified model against the simulator's
   `equivalent_damping_true`; skipped with a message when sample_logs or rig.sim is absent.

Usage: python bench/identify.py [--quick] [--baseline-only] [--stepper-only]   (--quick: skip the
cross-validation)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

if "--baseline-only" in sys.argv:  # before numpy loads OpenBLAS (see part 2 above)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from identify.dataset import load_manifest, load_sources  # noqa: E402
from identify.fitting import data_scales, fit, global_start  # noqa: E402
from identify.jobs import prepare_dataset  # noqa: E402
from identify.models import MODEL_NAMES, DamperModel  # noqa: E402
from identify.problem import Problem, build_windows  # noqa: E402
from identify.validation import compare_models, cross_validate, evaluate, format_group  # noqa: E402

MANIFEST = ROOT.parent / "shared" / "datasets" / "utfsm-mr-damper" / "manifest.toml"
SAMPLE_LOGS = ROOT / "sample_logs"
KEY = "one_cycle_rmse_over_max"


def real_data(quick: bool) -> dict:
    tests = prepare_dataset(load_manifest(MANIFEST))
    out: dict = {"tests": len(tests), "global": {}}
    print(f"== real data: {len(tests)} tests from {MANIFEST.parent.name}")
    for name in MODEL_NAMES:
        t0 = time.perf_counter()
        result = fit(name, tests, seed=0)
        elapsed = time.perf_counter() - t0
        _, mean = evaluate(result.model, tests)
        out["global"][name] = {"fit_time_s": elapsed, "in_sample_" + KEY: mean[KEY], "n_params": result.n_params,
                               "aic": result.aic, "bic": result.bic}
        print(f"  global {name:<9} fit {elapsed:6.2f} s  params {result.n_params:3d}  in-sample {KEY} "
              f"{mean[KEY]:.4f}  BIC {result.bic:.0f}")
    ranked = compare_models(tests, seed=0, holdout=("frequency", 0.25))
    out["heldout_0p25hz"] = {c.model: c.heldout_mean[KEY] for c in ranked}
    out["auto_best"] = ranked[0].model
    print("  held-out 0.25 Hz (trained on 0.1, 0.5 Hz and 5 mm/3 Hz): "
          + ", ".join(f"{c.model} {c.heldout_mean[KEY]:.4f}" for c in ranked) + f"  -> auto picks {ranked[0].model}")
    if not quick:
        out["cv"] = {}
        for name in dict.fromkeys(["spencer", ranked[0].model]):
            for by in ("frequency", "amplitude", "test"):
                folds = cross_validate(name, tests, by, seed=0)
                scores = {format_group(f.held_out): f.mean[KEY] for f in folds}
                mean = float(np.mean(list(scores.values())))
                out["cv"][f"{name}/{by}"] = {"folds": scores, "mean": mean}
                print(f"  CV {name:<9} leave-one-{by}-out: " + ", ".join(f"{k}: {v:.4f}" for k, v in scores.items())
                      + f"  mean {mean:.4f}", flush=True)
    return out


# ---- plain baseline: the model ODE in Python, integrated by solve_ivp ----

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
    from identify.fitting import local_fit, set_substep_reference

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
        from identify.fitting import set_substep_reference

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


def stepper(export_path: Path) -> dict:
    """Closed-loop use of the exported stepper: 2 dampers, 60 s at 1 kHz, inside one njit loop."""
    from numba import njit

    from identify import kernels
    from identify.export import load_controller_model

    @njit(cache=False)
    def loop(coeffs, states, n_steps, dt, u):
        total = 0.0
        for i in range(n_steps):
            t = i * dt
            for d in range(states.shape[0]):
                x = 0.02 * np.sin(2 * np.pi * 1.3 * t + d) + 0.003 * np.sin(2 * np.pi * 7.1 * t)
                v = 0.02 * 2 * np.pi * 1.3 * np.cos(2 * np.pi * 1.3 * t + d) + 0.003 * 2 * np.pi * 7.1 * np.cos(
                    2 * np.pi * 7.1 * t)
                total += kernels.step(states[d], coeffs, x, v, u, dt)
        return total

    model = load_controller_model(export_path)
    u = 0.5 * (model.u_at_c_min + model.u_at_c_max)
    loop(model.coeffs, np.stack([model.make_state(), model.make_state()]), 10, 1e-3, u)  # compile
    states = np.stack([model.make_state(), model.make_state()])
    t0 = time.perf_counter()
    loop(model.coeffs, states, 60_000, 1e-3, u)
    elapsed = time.perf_counter() - t0
    print(f"== stepper ({model.name} export): 2 dampers x 60 s at 1 kHz in one njit loop: {elapsed * 1e3:.1f} ms "
          f"({elapsed / 120_000 * 1e9:.0f} ns per step)")
    return {"model": model.name, "wall_s_2_dampers_60s_1khz": elapsed, "ns_per_step": elapsed / 120_000 * 1e9}


def sample_logs() -> dict:
    runs = sorted(p.parent for p in SAMPLE_LOGS.glob("*/run.json"))
    if not runs:
        print(f"== sample_logs: none in {SAMPLE_LOGS}: skipped")
        return {"skipped": "no sample_logs runs"}
    try:
        from rig.sim.damper import equivalent_damping_true
    except ImportError as exc:
        print(f"== sample_logs: rig.sim.damper not importable ({exc}): skipped")
        return {"skipped": "rig.sim.damper absent"}
    from identify.export import model_c_eq

    out = {}
    lag_runs = [r for r in runs if any(s.get("voltage_commands") for s in json.loads((r / "run.json").read_text())
                                       .get("steps", []))]
    runs = [r for r in runs if r not in lag_runs]
    for run in lag_runs:
        out[run.name] = input_lag_against_truth(run, runs)
    for run in runs:
        data = load_sources([run])
        tests = prepare_dataset(data)
        print(f"== sample_logs/{run.name}: {len(tests)} steps")
        for name in ("viscous", "spencer"):
            t0 = time.perf_counter()
            result = fit(name, tests, seed=0)
            elapsed = time.perf_counter() - t0
            errs = []
            for t, rec in zip(tests, data.tests, strict=True):
                temp = float(np.mean(rec.damper_temperature_c)) if rec.damper_temperature_c is not None else 40.0
                truth = equivalent_damping_true(float(np.clip(t.level, -20, 150)), t.nominal_amplitude_m or t.amplitude_m,
                                                t.nominal_frequency_hz or t.frequency_hz, temp)
                errs.append(model_c_eq(result.model, t.amplitude_m, t.frequency_hz, t.level) / truth - 1)
            _, mean = evaluate(result.model, tests)
            out[f"{run.name}/{name}"] = {"fit_time_s": elapsed, KEY: mean[KEY],
                                         "c_eq_max_abs_rel_error": float(np.max(np.abs(errs)))}
            print(f"  {name:<9} fit {elapsed:6.2f} s  {KEY} {mean[KEY]:.4f}  c_eq vs simulator truth: max |err| "
                  f"{100 * np.max(np.abs(errs)):.2f} %")
    return out


def input_lag_against_truth(lag_run: Path, level_runs: list[Path]) -> dict:
    """The input lag identified from a run that switches the voltage during the motion (levels from the
    constant-voltage runs), against the lag the simulator's own noise-free chain implies for the same
    model (rig.sim.response: amplifier slew, stack lag, valve; no command transit)."""
    from identify.dataset import load_run
    from identify.input_lag import lag_implied_by
    from rig.sim.response import run_truth_forces

    tests = prepare_dataset(load_sources([*level_runs, lag_run]))
    t0 = time.perf_counter()
    result = fit("spencer", tests, seed=0)
    elapsed = time.perf_counter() - t0
    lag = result.input_lag
    print(f"== sample_logs/{lag_run.name}: spencer fit {elapsed:.2f} s with {[r.name for r in level_runs]}")
    if lag is None:
        print("  input lag: not identified")
        return {"identified": False}
    records = load_run(lag_run).tests
    truth = run_truth_forces(json.loads((lag_run / "run.json").read_text())["steps"], records)
    by_name = {t.name: t for t in tests}
    equivalent = lag_implied_by(result.model, [by_name[r.name] for r in records], truth)
    print(f"  input lag identified {1e3 * lag.tau_s:.2f} ms (se {1e3 * lag.stderr_s:.2f}, 95 % "
          f"{1e3 * lag.ci95_s[0]:.2f}..{1e3 * lag.ci95_s[1]:.2f}) from {len(lag.tests)} switching steps; the "
          f"simulator's chain implies {1e3 * equivalent.tau_s:.2f} ms (the rest: the command path)")
    return {"identified": True, "tau_s": lag.tau_s, "stderr_s": lag.stderr_s, "ci95_s": list(lag.ci95_s),
            "truth_equivalent_tau_s": equivalent.tau_s, "fit_time_s": elapsed}


def baseline_subprocess(args: argparse.Namespace) -> dict:
    """Part 2 in a sub-process, so its OpenBLAS thread setting does not change the other parts."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--baseline-only", "--repeats", str(args.repeats),
           "--baseline-max-nfev", str(args.baseline_max_nfev), "--baseline-levels", args.baseline_levels,
           "--baseline-diff-step", repr(args.baseline_diff_step)]
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, check=True)
    lines = proc.stdout.strip().splitlines()
    print("\n".join(lines[:-1]))
    return json.loads(lines[-1])["baseline"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip the cross-validation")
    parser.add_argument("--baseline-max-nfev", type=int, default=40)
    parser.add_argument("--stepper-only", action="store_true", help="only the closed-loop stepper timing")
    parser.add_argument("--baseline-only", action="store_true", help="only the solve_ivp baseline comparison")
    parser.add_argument("--repeats", type=int, default=7, help="runs of pzdrig's fit in the baseline comparison")
    parser.add_argument("--baseline-diff-step", type=float, default=1e-6,
                        help="the baseline's finite-difference step in the unit box (pzdrig's own step is 1e-6)")
    parser.add_argument("--baseline-levels", default="0,1",
                        help="input levels (A) of the real-data tests in the baseline comparison, comma-separated")
    parser.add_argument("--sample-logs-only", action="store_true",
                        help="only the simulated-rig sample_logs (c_eq against the truth, the input lag)")
    args = parser.parse_args()
    if args.sample_logs_only:
        print(json.dumps({"bench": "identify", "sample_logs": sample_logs()}))
        return 0
    if MANIFEST.is_file():
        fit("spencer", prepare_dataset(load_manifest(MANIFEST))[:2], seed=0, de_maxiter=1)  # warm the numba cache
    report: dict = {"bench": "identify"}
    levels = tuple(float(u) for u in args.baseline_levels.split(","))
    if args.baseline_only:
        if MANIFEST.is_file():
            report["baseline"] = baseline(args.baseline_max_nfev, levels, args.repeats, args.baseline_diff_step)
        else:
            print(f"== baseline: {MANIFEST} absent: skipped")
            report["baseline"] = {"skipped": "real data absent"}
        print(json.dumps(report))
        return 0
    if args.stepper_only and MANIFEST.is_file():
        import tempfile

        from identify.export import write_export
        from identify.jobs import run_identification

        with tempfile.TemporaryDirectory() as tmp:
            result = run_identification([MANIFEST], "spencer", None, seed=0, make_plots=False)
            write_export(result.controller_export, Path(tmp) / "spencer.json")
            report["stepper"] = stepper(Path(tmp) / "spencer.json")
        print(json.dumps(report))
        return 0
    if MANIFEST.is_file():
        report["real"] = real_data(args.quick)
        report["baseline"] = baseline_subprocess(args)
        import tempfile

        from identify.export import write_export
        from identify.jobs import run_identification

        with tempfile.TemporaryDirectory() as tmp:
            result = run_identification([MANIFEST], "spencer", None, seed=0, make_plots=False)
            write_export(result.controller_export, Path(tmp) / "spencer.json")
            report["stepper"] = stepper(Path(tmp) / "spencer.json")
    else:
        print(f"== real data: {MANIFEST} absent: skipped")
    report["sample_logs"] = sample_logs()
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
