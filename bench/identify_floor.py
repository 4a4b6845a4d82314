"""What the real data allow: a model-free floor of the held-out error when a whole frequency is left out.

For each current, the force level of a test (half the difference between the force at peak positive and
at peak negative velocity, last steady cycle) is predicted from the same current's other tests by linear
interpolation in log(peak velocity) (linear extrapolation from the two nearest tests outside the range).
A model whose loop *shape* were perfect would still miss by that level error, so the held-out one-cycle
RMSE/max|F| of the test cannot be much below |level error| x RMS(F)/max|F| (of the measured cycle). The
in-sample line does the same with a power law F_level = a(u) V^p(u) fitted to all four tests of a current:
the part of the error that no smooth dependence on velocity can remove.

Usage: python bench/identify_floor.py [MANIFEST]  (default: ../shared/datasets/utfsm-mr-damper); prints a
table per held-out frequency and ends with one JSON line.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from identify.dataset import load_manifest  # noqa: E402
from identify.jobs import prepare_dataset  # noqa: E402
from identify.preprocess import PreparedTest  # noqa: E402
from identify.validation import group_key  # noqa: E402

MANIFEST = ROOT.parent / "shared" / "datasets" / "utfsm-mr-damper" / "manifest.toml"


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


def main() -> int:
    manifest = Path(sys.argv[1]) if len(sys.argv) > 1 else MANIFEST
    if not manifest.is_file():
        print(f"{manifest} absent: skipped")
        print(json.dumps({"bench": "identify_floor", "skipped": str(manifest)}))
        return 0
    rows = [level_row(t) for t in prepare_dataset(load_manifest(manifest))]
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
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
