"""Metrics of step and random records (``identify.record_kind``), over their scored chunks
(``PreparedTest.steady_slice``: the record after its run-in).

Every step or random record:

- ``nrmse_std``: RMSE / std(F) (the normalised error of random-excitation identification);
- ``peak_error``: max |F_pred - F| / max |F|;
- ``low_velocity_rmse_over_std``: RMSE over the samples with |v| < ``LOW_VELOCITY_M_S`` (the pre-yield
  region, where hysteresis models differ most) / std(F) (NaN when there are none);
- ``e_t``, ``r2`` as for sines (``identify.metrics``).

Step records, in addition, per input step (``record_kind.step_times``) whose force changes by at least
``MIN_STEP_FRACTION`` of max |F|: the force's t63 and t90, the time from the input step until the force
(3-sample running mean) has covered 63 % / 90 % of its change from the level before the step (median of
the last ``PRE_S``) to the level late in the dwell (median of its last quarter, dwell cut at
``MAX_DWELL_S``), measured and predicted: means in ms (``t63_measured_ms``, ``t63_predicted_ms``,
``t90_...``), the mean absolute difference per step (``t63_error_ms``, ``t90_error_ms``) and
``steps_scored``.
"""

from __future__ import annotations

import numpy as np
from pzdrig.identify.preprocess import PreparedTest
from pzdrig.identify.record_kind import step_levels, step_times

LOW_VELOCITY_M_S = 0.05
MIN_STEP_FRACTION = 0.05
PRE_S = 0.01
MAX_DWELL_S = 0.5


def random_metrics(test: PreparedTest, predicted_n: np.ndarray) -> dict[str, float]:
    """The metrics every step or random record gets (module docstring)."""
    sl = test.steady_slice
    f = test.force_n[sl]
    err = predicted_n[sl] - f
    std = max(float(np.std(f)), 1e-12)
    slow = np.abs(test.velocity_m_s[sl]) < LOW_VELOCITY_M_S
    sse, sst = float(err @ err), float(np.sum((f - f.mean()) ** 2))
    return {
        "nrmse_std": float(np.sqrt(np.mean(err ** 2)) / std),
        "peak_error": float(np.max(np.abs(err)) / max(float(np.max(np.abs(f))), 1e-12)),
        "low_velocity_rmse_over_std": float(np.sqrt(np.mean(err[slow] ** 2)) / std) if slow.any() else float("nan"),
        "e_t": float(np.sqrt(sse / sst)) if sst > 0 else float("nan"),
        "r2": 1.0 - sse / sst if sst > 0 else float("nan"),
    }


def _crossing_time(t: np.ndarray, f: np.ndarray, pre: float, delta: float, fraction: float) -> float:
    smooth = np.convolve(f, np.ones(3) / 3, mode="same") if len(f) >= 3 else f
    reached = np.flatnonzero((smooth - pre) / delta >= fraction)
    return float(t[reached[0]] - t[0]) if len(reached) else float("nan")


def step_response_times(time_s: np.ndarray, force_n: np.ndarray, steps: np.ndarray, ends: np.ndarray,
                        scale_n: float) -> list[tuple[float, float] | None]:
    """(t63, t90) in s of ``force_n`` after each step index (None for a step whose force changes by less
    than MIN_STEP_FRACTION of ``scale_n``); ``ends``: the index where each dwell ends."""
    fs = 1.0 / float(np.median(np.diff(time_s)))
    n_pre = max(2, int(round(PRE_S * fs)))
    out: list[tuple[float, float] | None] = []
    for i, j in zip(steps, ends, strict=True):
        j = min(int(j), int(i + MAX_DWELL_S * fs))
        if i - n_pre < 0 or j - i < 8:
            out.append(None)
            continue
        pre = float(np.median(force_n[i - n_pre:i]))
        post = float(np.median(force_n[j - max(2, (j - i) // 4):j]))
        delta = post - pre
        if abs(delta) < MIN_STEP_FRACTION * scale_n:
            out.append(None)
            continue
        t, f = time_s[i:j], force_n[i:j]
        out.append((_crossing_time(t, f, pre, delta, 0.63), _crossing_time(t, f, pre, delta, 0.9)))
    return out


def step_metrics(test: PreparedTest, predicted_n: np.ndarray) -> dict[str, float]:
    """t63 / t90 of the measured and the predicted force after the input steps (module docstring)."""
    levels = step_levels(test.input_u)
    first = int(test.cycle_starts[test.steady[0]]) if test.steady else 0
    steps = step_times(test.time_s, test.input_u, levels) if levels is not None else np.array([], int)
    steps = steps[steps >= first]
    ends = np.append(steps[1:], len(test.time_s))
    scale = float(np.max(np.abs(test.force_n[test.steady_slice])))
    meas = step_response_times(test.time_s, test.force_n, steps, ends, scale)
    pred = step_response_times(test.time_s, predicted_n, steps, ends, scale)
    pairs = [(m, p) for m, p in zip(meas, pred, strict=True)
             if m is not None and p is not None and np.all(np.isfinite(m + p))]
    out: dict[str, float] = {"steps_scored": float(len(pairs))}
    for k, name in ((0, "t63"), (1, "t90")):
        if pairs:
            m = np.array([a[k] for a, _ in pairs]) * 1e3
            p = np.array([b[k] for _, b in pairs]) * 1e3
            out.update({f"{name}_measured_ms": float(m.mean()), f"{name}_predicted_ms": float(p.mean()),
                        f"{name}_error_ms": float(np.mean(np.abs(p - m)))})
        else:
            out.update({f"{name}_measured_ms": float("nan"), f"{name}_predicted_ms": float("nan"),
                        f"{name}_error_ms": float("nan")})
    return out
