"""Goodness-of-fit metrics of a predicted force against the measured one.

Per test, over its steady cycles (``PreparedTest.steady``):

- ``nrmse``: RMSE / (max F - min F) over the steady cycles;
- ``one_cycle_rmse_over_max``: RMSE / max|F| over the last steady cycle (the original authors' score);
- ``e_t``, ``e_x``, ``e_v``: Spencer et al. (1997) error norms, the RMS force error weighted by dt,
  |dx| and |dv| over the steady cycles, each divided by the same weighting of (F - mean F);
- ``energy_error``: (E_pred - E_meas) / E_meas with E the energy dissipated per cycle (mean over
  steady cycles);
- ``r2``: 1 - SSE / SST over the steady cycles.

Step and random records get the metrics of ``identify.metrics_dynamic`` instead (NRMSE = RMSE/std(F),
peak error, the error at low velocity; t63/t90 after each input step); every row names its ``kind``.
Means (``mean_metrics``) are over the tests that have a finite value of each metric.
"""

from __future__ import annotations

import numpy as np
from pzdrig.identify.preprocess import PreparedTest, cycle_energy


def _weighted_ratio(err: np.ndarray, dev: np.ndarray, weight: np.ndarray) -> float:
    den = float(np.sum(dev ** 2 * weight))
    return float(np.sqrt(np.sum(err ** 2 * weight) / den)) if den > 0 else float("nan")


def metrics_for_test(test: PreparedTest, predicted_n: np.ndarray) -> dict:
    """Metrics of ``predicted_n`` (same length as the test arrays) by the test's kind, with ``kind``."""
    if test.kind == "sine":
        return {"kind": "sine", **sine_metrics(test, predicted_n)}
    from pzdrig.identify.metrics_dynamic import random_metrics, step_metrics

    out = {"kind": test.kind, **random_metrics(test, predicted_n)}
    if test.kind == "steps":
        out.update(step_metrics(test, predicted_n))
    return out


def sine_metrics(test: PreparedTest, predicted_n: np.ndarray) -> dict[str, float]:
    """Metrics of ``predicted_n`` (same length as the test arrays) over the test's steady cycles."""
    sl = test.steady_slice
    f = test.force_n[sl]
    p = predicted_n[sl]
    err = p - f
    dev = f - f.mean()
    t = test.time_s[sl]
    dt = np.gradient(t)
    dx = np.abs(np.gradient(test.displacement_m[sl]))
    dv = np.abs(np.gradient(test.velocity_m_s[sl]))
    last = test.cycle_slice(test.steady[-1])
    f_last = test.force_n[last]
    e_meas = [cycle_energy(test.displacement_m[test.cycle_slice(k)], test.force_n[test.cycle_slice(k)])
              for k in test.steady]
    e_pred = [cycle_energy(test.displacement_m[test.cycle_slice(k)], predicted_n[test.cycle_slice(k)])
              for k in test.steady]
    sse = float(err @ err)
    sst = float(dev @ dev)
    return {
        "nrmse": float(np.sqrt(np.mean(err ** 2)) / max(np.ptp(f), 1e-12)),
        "one_cycle_rmse_over_max": float(np.sqrt(np.mean((predicted_n[last] - f_last) ** 2))
                                         / max(np.max(np.abs(f_last)), 1e-12)),
        "e_t": _weighted_ratio(err, dev, dt),
        "e_x": _weighted_ratio(err, dev, dx),
        "e_v": _weighted_ratio(err, dev, dv),
        "energy_error": float((np.mean(e_pred) - np.mean(e_meas)) / np.mean(e_meas)) if np.mean(e_meas) else float("nan"),
        "r2": 1.0 - sse / sst if sst > 0 else float("nan"),
    }


METRIC_NAMES = ("nrmse", "one_cycle_rmse_over_max", "e_t", "e_x", "e_v", "energy_error", "r2")


def mean_metrics(per_test: list[dict]) -> dict[str, float]:
    """Mean of each numeric metric over the tests with a finite value of it (energy_error as mean absolute
    error); metrics no test has a finite value of are left out (the export is strict JSON)."""
    out: dict[str, float] = {}
    names = list(dict.fromkeys(k for m in per_test for k in m if k not in ("test", "kind")))
    for name in names:
        vals = [abs(m[name]) if name == "energy_error" else m[name] for m in per_test
                if isinstance(m.get(name), (int, float)) and np.isfinite(m[name])]
        if vals:
            out[name] = float(np.mean(vals))
    return out
