"""What the real data allow: a model-free floor of the held-out error when a whole frequency is left out.

For each current, the force level of a test (half the difference between the force at peak positive and
at peak negative velocity, last steady cycle) is predicted from the same current's other tests by linear
interpolation in log(peak velocity) (linear extrapolation from the two nearest tests outside the range).
A model whose loop *shape* were perfect would still miss by that level error, so the held-out one-cycle
RMSE/max|F| of the test cannot be much below |level error| x RMS(F)/max|F| (of the measured cycle). The
in-sample line does the same with a power law F_level = a(u) V^p(u) fitted to all four tests of a current:
the part of the error that no smooth dependence on velocity can remove.

The second part is how far each test is from stationary: the change of the energy dissipated per cycle
over its steady cycles (a model of motion and current alone cannot follow a drifting damper). The third
part is the floor of a model family: each model fitted to the tests of one current alone
(all its parameters free for that current, in-sample). No global fit of that family, and so no held-out
prediction by it, can score much better on those tests (the fit minimises a weighted least squares close
to, not equal to, the one-cycle metric).

Usage: python bench/identify_floor.py [MANIFEST] [--models spencer,spencer-scaled]  (default:
../shared/datasets/utfsm-mr-damper, spencer-scaled); prints a table per held-out frequency, the
per-current fits, and ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pzdrig.identify.dataset import load_manifest  # noqa: E402
from pzdrig.identify.fitting import fit  # noqa: E402
from pzdrig.identify.jobs import prepare_dataset  # noqa: E402
from pzdrig.identify.preprocess import PreparedTest  # noqa: E402
from pzdrig.identify.validation import evaluate, group_key  # noqa: E402

MANIFEST = ROOT.parent / "shared" / "datasets" / "utfsm-mr-damper" / "manifest.toml"
KEY = "one_cycle_rmse_over_max"


def level_row(test: PreparedTest) -> dict:
    """Peak velocity (m/s), force level (N) and RMS/max of the force over the last steady cycle."""
    sl = test.cycle_slice(test.steady[-1])
    v, f = test.velocity_m_s[sl], test.force_n[sl]
    return {"test": test.name, "u": test.level, "frequency_hz": group_key(test, "frequency"),
            "v_peak_m_s": float(v.max()), "level_n": float(0.5 * (f[np.argmax(v)] - f[np.argmin(v)])),
            "rms_over_max": float(np.sqrt(np.mean(f ** 2)) / np.max(np.abs(f)))}


def interpolate_log(v_train: np.ndarray, f_train: np.ndarray, v: float) -> float:
    """Linear in log(v) through the training points; outside them, the line through the two nearest."""
    order = np.argsort(v_train)
    lv, fv = np.log(v_train[order]), f_train[order]
    x = np.log(v)
    if lv[0] <= x <= lv[-1]:
        return float(np.interp(x, lv, fv))
    pair = slice(0, 2) if x < lv[0] else slice(-2, None)
    return float(np.polyval(np.polyfit(lv[pair], fv[pair], 1), x))


def per_current_fits(name: str, tests: list[PreparedTest]) -> dict:
    """``name`` fitted to each current's tests alone; in-sample one-cycle RMSE/max|F| per test."""
    print(f"== {name} fitted to one current at a time (in-sample: the family's floor at that current)")
    per_test: dict[str, float] = {}
    for u in sorted({t.level for t in tests}):
        same = [t for t in tests if t.level == u]
        per, mean = evaluate(fit(name, same, seed=0).model, same)
        per_test.update({p["test"]: p[KEY] for p in per})
        print(f"  u = {u:g}: mean {mean[KEY]:.4f}  (" + ", ".join(f"{p['test']} {p[KEY]:.3f}" for p in per) + ")",
              flush=True)
    mean_all = float(np.mean(list(per_test.values())))
    print(f"  {name}: mean over all {len(per_test)} tests {mean_all:.4f}")
    return {"per_test": per_test, "mean": mean_all}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("manifest", nargs="?", type=Path, default=MANIFEST)
    parser.add_argument("--models", default="spencer-scaled", help="comma-separated; '' skips the per-current fits")
    args = parser.parse_args()
    manifest = args.manifest
    if not manifest.is_file():
        print(f"{manifest} absent: skipped")
        print(json.dumps({"bench": "identify_floor", "skipped": str(manifest)}))
        return 0
    tests = prepare_dataset(load_manifest(manifest))
    rows = [level_row(t) for t in tests]
    currents = sorted({r["u"] for r in rows})
    frequencies = sorted({r["frequency_hz"] for r in rows})
    report: dict = {"bench": "identify_floor", "heldout_floor": {}, "level_errors": {}}
    print(f"== model-free floor of the held-out one-cycle RMSE/max|F| ({manifest.parent.name}, {len(rows)} tests)")
    for held_f in frequencies:
        floors = []
        for u in currents:
            same = [r for r in rows if r["u"] == u]
            held = [r for r in same if r["frequency_hz"] == held_f]
            train = [r for r in same if r["frequency_hz"] != held_f]
            if len(held) != 1 or len(train) < 2:
                continue
            pred = interpolate_log(np.array([r["v_peak_m_s"] for r in train]),
                                   np.array([r["level_n"] for r in train]), held[0]["v_peak_m_s"])
            err = pred / held[0]["level_n"] - 1.0
            floors.append(abs(err) * held[0]["rms_over_max"])
            report["level_errors"][held[0]["test"]] = err
            print(f"  {held_f:g} Hz out, u = {u:g}: level predicted {pred:7.1f} N, measured "
                  f"{held[0]['level_n']:7.1f} N ({100 * err:+5.1f} %) -> floor {floors[-1]:.3f}")
        report["heldout_floor"][f"{held_f:g}"] = float(np.mean(floors))
        print(f"  {held_f:g} Hz held out: mean floor {np.mean(floors):.3f}")
    insample = []
    for u in currents:
        same = [r for r in rows if r["u"] == u]
        lv = np.log([r["v_peak_m_s"] for r in same])
        lf = np.log([r["level_n"] for r in same])
        pred = np.exp(np.polyval(np.polyfit(lv, lf, 1), lv))
        insample += [abs(p / r["level_n"] - 1.0) * r["rms_over_max"] for p, r in zip(pred, same, strict=True)]
    report["insample_floor_power_law"] = float(np.mean(insample))
    print(f"  in-sample (power law a(u) V^p(u) per current, all tests): mean floor {np.mean(insample):.3f}")
    print("== stationarity: change of the energy dissipated per cycle over each test's steady cycles")
    report["energy_drift"] = {t.name: t.energy_drift for t in tests}
    for u in currents:
        same = [t for t in tests if t.level == u]
        print(f"  u = {u:g}: " + ", ".join(f"{t.name} {100 * t.energy_drift:+.1f} % ({len(t.steady)})" for t in same))
    report["per_current_fit"] = {}
    for name in filter(None, args.models.split(",")):
        report["per_current_fit"][name] = per_current_fits(name, tests)
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
