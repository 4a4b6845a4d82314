"""Monte-Carlo calibration of the reported parameter uncertainty (identify.fitting.fit).

For each model (the known parameter sets of tests/identify/test_recovery.py, 4 tests at 2 input levels)
and each noise scenario, fits ``--draws`` independent noise draws and measures, per parameter, the
standardised error in the fit variable ((fitted - true) / se, the scale on which the 95 % intervals are
built) and the empirical coverage of the reported 95 % intervals. Besides the estimator the fit reports,
it recomputes on the same Jacobian the classical s^2 (J^T J)^-1, the AR(1)-inflated one (the estimator
before the AR(p) sandwich) and the Newey-West (HAC) sandwich for comparison. Also reports the noise-free bias (the fit of noise-free data) in se units.

    python bench/identify_coverage.py --draws 40
    python bench/identify_coverage.py --models viscous,spencer --scenarios coloured --draws 100

Prints figures and ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# bench/identify.py would shadow the identify package: take the script's folder off the path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "identify")]

from id_synth import synthetic_tests  # noqa: E402
from pzdrig.identify import uncertainty  # noqa: E402
from pzdrig.identify.dataset import TestRecord  # noqa: E402
from pzdrig.identify.fitting import fit, set_substep_reference  # noqa: E402
from pzdrig.identify.models import DamperModel  # noqa: E402
from pzdrig.identify.preprocess import prepare  # noqa: E402
from pzdrig.identify.problem import Problem, build_windows, dvalue_dunit, to_unit  # noqa: E402
from test_recovery import CONDITIONS, FIT_KWARGS, NOISE, TRUE, true_model  # noqa: E402

Z95 = 1.959963984540054


def prepared(model: DamperModel, seed: int, noise: dict):
    return [prepare(TestRecord(name=n, time_s=t, displacement_m=x, velocity_m_s=v, force_n=f, input_u=u,
                               amplitude_m=a, frequency_hz=fr, source=n))
            for n, t, x, v, f, u, a, fr in synthetic_tests(model, CONDITIONS, seed=seed, **noise)]


def alternative_se(result, tests) -> dict[str, np.ndarray]:
    """se of the fit variables by each estimator, on the fitted model's Jacobian."""
    model = result.model
    set_substep_reference(model, model.values)
    problem = Problem(model, build_windows(tests, points_per_cycle=FIT_KWARGS.get("points_per_cycle", 200)))
    z = problem.unit_of(model.values)
    r, jac = problem.residuals(z), problem.jacobian(z)
    model.substep_rate_ref = 0.0
    offsets = np.cumsum([0] + [int(w.mask.sum()) for w in problem.windows])
    n, p = jac.shape
    classical = np.linalg.pinv(jac.T @ jac, rcond=1e-12) * float(r @ r) / max(n - p, 1)
    ar1, _factor = uncertainty.ar1_covariance(jac, r, offsets)
    hac, _lag = uncertainty.hac_covariance(jac, r, offsets)
    return {k: np.sqrt(np.clip(np.diag(c), 0, None)) for k, c in
            (("classical", classical), ("ar1", ar1), ("hac", hac))}, problem, z


def run(name: str, scenario: str, draws: int, first_seed: int) -> dict:
    dependence, _listed = TRUE[name]
    model = true_model(name)  # unlisted free parameters keep their defaults
    true = dict(model.values)
    noise = NOISE[scenario]
    names = list(true)
    zs: dict[str, list[np.ndarray]] = {"reported": []}
    se_z_reported = []
    half_width = []
    times = []
    for k in range(draws):
        tests = prepared(model, first_seed + k, noise)
        t0 = time.perf_counter()
        result = fit(name, tests, dependence=dependence, **FIT_KWARGS)
        times.append(time.perf_counter() - t0)
        est = {e.name: e for e in result.estimates}
        ses, problem, z = alternative_se(result, tests)
        z_true = np.array([to_unit(p, true[p.name]) for p in problem.free])
        err = z - z_true
        se_reported = np.array([est[p.name].stderr for p in problem.free]) / np.abs(
            [dvalue_dunit(p, zi) for p, zi in zip(problem.free, z, strict=True)])
        zs["reported"].append(err / se_reported)
        se_z_reported.append(se_reported)
        for key, se in ses.items():
            zs.setdefault(key, []).append(err / se)
        half_width.append([0.5 * (est[n].ci95[1] - est[n].ci95[0]) / abs(true[n]) if true[n] else np.nan
                           for n in names])  # relative width only for non-zero true values
    # noise-free bias, in units of the mean reported se
    clean = fit(name, prepared(model, 0, {**noise, "noise_frac": 0.0, "force_quantum_n": 0.0,
                                          "displacement_quantum_m": 0.0}), dependence=dependence,
                **FIT_KWARGS)
    clean_problem = Problem(clean.model, [])
    clean_z = np.array([to_unit(p, clean.model.values[p.name]) for p in clean_problem.free])
    z_true = np.array([to_unit(p, true[p.name]) for p in clean_problem.free])
    order = [p.name for p in clean_problem.free]
    out = {"model": name, "scenario": scenario, "draws": draws, "parameters": order,
           "fit_time_s_median": float(np.median(times)), "estimators": {}}
    for key, arr in zs.items():
        a = np.array(arr)
        inside = np.abs(a) <= Z95
        out["estimators"][key] = {
            "coverage": float(inside.mean()),
            "coverage_per_parameter": dict(zip(order, inside.mean(axis=0).round(3).tolist(), strict=True)),
            "z_mean": dict(zip(order, a.mean(axis=0).round(2).tolist(), strict=True)),
            "z_sd": dict(zip(order, a.std(axis=0, ddof=1).round(2).tolist(), strict=True)),
            "max_abs_z": float(np.max(np.abs(a))),
        }
    # the noise-free fit's error over the median reported se (a bias of the data/fit set-up, not noise)
    shift = (clean_z - z_true) / np.median(se_z_reported, axis=0)
    out["noise_free_shift_z"] = dict(zip(order, shift.round(2).tolist(), strict=True))
    out["half_width_over_value_median"] = float(np.nanmedian(half_width))
    out["half_width_over_value"] = dict(zip(names, np.nanmedian(half_width, axis=0).round(4).tolist(), strict=True))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default=",".join(TRUE))
    ap.add_argument("--scenarios", default=",".join(NOISE))
    ap.add_argument("--draws", type=int, default=40)
    ap.add_argument("--first-seed", type=int, default=1000)
    args = ap.parse_args()
    results = []
    for scenario in args.scenarios.split(","):
        print(f"== noise scenario {scenario}: {NOISE[scenario]}")
        for name in args.models.split(","):
            res = run(name, scenario, args.draws, args.first_seed)
            results.append(res)
            cov = " ".join(f"{k} {v['coverage']:.3f}" for k, v in res["estimators"].items())
            print(f"{name:15s} draws {args.draws}: coverage of 95 % intervals: {cov}; fit "
                  f"{res['fit_time_s_median']:.2f} s; median half-width/value {res['half_width_over_value_median']:.4f}")
            rep = res["estimators"]["reported"]
            for p in res["parameters"]:
                print(f"    {p:12s} cover {rep['coverage_per_parameter'][p]:.2f} z mean {rep['z_mean'][p]:+.2f} "
                      f"sd {rep['z_sd'][p]:.2f} | sd classical {res['estimators']['classical']['z_sd'][p]:.2f} "
                      f"ar1 {res['estimators']['ar1']['z_sd'][p]:.2f} hac {res['estimators']['hac']['z_sd'][p]:.2f}",
                  f" | noise-free shift {res['noise_free_shift_z'][p]:+.2f}", flush=True)
    summary = {r["model"] + "/" + r["scenario"]: {k: round(v["coverage"], 3) for k, v in r["estimators"].items()}
               for r in results}
    print(json.dumps({"bench": "identify_coverage", "draws": args.draws, "coverage": summary}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
