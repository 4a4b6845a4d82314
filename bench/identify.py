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

Parts 2 and 3 are in identify_baseline.py and identify_sample_logs.py (paths and metric: identify_common.py).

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
from identify_common import KEY, MANIFEST, ROOT  # noqa: E402

sys.path.insert(0, str(ROOT))  # before bench/ (this script's folder): bench/identify.py would shadow the package

from identify_baseline import baseline  # noqa: E402
from identify_sample_logs import sample_logs  # noqa: E402
from pzdrig.identify.dataset import load_manifest  # noqa: E402
from pzdrig.identify.fitting import fit  # noqa: E402
from pzdrig.identify.jobs import prepare_dataset  # noqa: E402
from pzdrig.identify.models import MODEL_NAMES  # noqa: E402
from pzdrig.identify.validation import compare_models, cross_validate, evaluate, format_group  # noqa: E402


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


def stepper(export_path: Path) -> dict:
    """Closed-loop use of the exported stepper: 2 dampers, 60 s at 1 kHz, inside one njit loop."""
    from numba import njit
    from pzdrig.identify import kernels
    from pzdrig.identify.export import load_controller_model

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

        from pzdrig.identify.export import write_export
        from pzdrig.identify.jobs import run_identification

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

        from pzdrig.identify.export import write_export
        from pzdrig.identify.jobs import run_identification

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
