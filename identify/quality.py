"""Data-quality checks on raw test records.

Errors (raise ``DataError`` naming file, column, problem): NaN/inf values, non-monotonic time, a
constant signal, too few samples. Warnings (returned as strings, kept in the record's provenance):
sampling gaps and clipping (flat tops at the signal's extremes).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pzdrig.identify.errors import DataError

if TYPE_CHECKING:
    from pzdrig.identify.dataset import TestRecord

MIN_SAMPLES = 20
GAP_FACTOR = 1.5  # a time step above 1.5x the median step is a gap
# clipping: a flat run at the signal's extreme, judged against a smooth peak of the local curvature
CLIP_RUN = 5  # flat runs at the extreme shorter than this are never called clipping
CLIP_LENGTH_FACTOR = 2.0  # clipped if the run is this many times longer than a smooth peak would sit
CLIP_OVERSHOOT = 3.0  # clipped if the flanks extrapolate above the run by this many (step + fit noise)
CLIP_FLANK_DROP = 0.1  # flanks: samples beside the run down to this fraction of the range below it
CLIP_MIN_FLANK = 3  # fewer flank samples than this before that drop: a steep edge (kink)


def _signals(record: TestRecord) -> list[tuple[str, np.ndarray | None]]:
    return [("time", record.time_s), ("displacement", record.displacement_m),
            ("velocity", record.velocity_m_s), ("force", record.force_n), ("input", record.input_u),
            ("temperature", record.damper_temperature_c)]


def check_raw_record(record: TestRecord) -> list[str]:
    """Raise DataError for unusable data; return warnings (also stored in record.provenance)."""
    src = record.source or record.name
    n = len(record.time_s)
    if n < MIN_SAMPLES:
        raise DataError(src, "time", f"only {n} samples (at least {MIN_SAMPLES} needed)")
    for column, values in _signals(record):
        if values is None:
            continue
        if len(values) != n:
            raise DataError(src, column, f"length {len(values)} differs from time length {n}")
        bad = ~np.isfinite(values)
        if bad.any():
            first = int(np.argmax(bad))
            raise DataError(src, column, f"{int(bad.sum())} NaN/inf values (first at row {first})")
    steps = np.diff(record.time_s)
    if (steps <= 0).any():
        row = int(np.argmax(steps <= 0)) + 1
        raise DataError(src, "time", f"time is not strictly increasing at row {row} "
                                     f"({record.time_s[row - 1]!r} -> {record.time_s[row]!r})")
    for column, values in (("displacement", record.displacement_m), ("force", record.force_n)):
        if np.ptp(values) <= 1e-12 * max(1.0, float(np.max(np.abs(values)))):
            raise DataError(src, column, f"constant signal (every value is {values[0]!r})")
    warnings: list[str] = []
    median_step = float(np.median(steps))
    gaps = steps > GAP_FACTOR * median_step
    if gaps.any():
        warnings.append(f"{src}: {int(gaps.sum())} sampling gaps in 'time' (largest {steps.max():.4g} s, "
                        f"median step {median_step:.4g} s)")
    for column, values in (("displacement", record.displacement_m), ("force", record.force_n)):
        for sign in (1.0, -1.0):
            found = clipped_extreme(record.time_s, values, sign)
            if found is not None:
                run, level, reason = found
                warnings.append(f"{src}: column '{column}' looks clipped ({run} consecutive samples at "
                                f"{level:.6g}; {reason})")
    record.provenance.setdefault("warnings", []).extend(warnings)
    return warnings


def quantisation_step(values: np.ndarray) -> float:
    """The signal's resolution: the smallest spacing of its distinct values (0 for fewer than 2),
    ignoring float round-off (spacings below 1e-9 of the largest magnitude). An upper bound of the
    quantisation step when a fast signal skips levels everywhere (then the check is more lenient)."""
    levels = np.unique(values)
    spacing = np.diff(levels)
    spacing = spacing[spacing > 1e-9 * max(abs(levels[0]), abs(levels[-1]))]
    return float(spacing.min()) if spacing.size else 0.0


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of every run of True in ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))


def clipped_extreme(time_s: np.ndarray, values: np.ndarray, sign: float = 1.0) -> tuple[int, float, str] | None:
    """Whether ``values`` is clipped at its maximum (``sign`` +1) or minimum (-1).

    Every run of at least CLIP_RUN samples at the extreme is judged against a smooth peak: a parabola
    is fitted to the flanks beside the run (up to 2x its length per side, while within CLIP_FLANK_DROP
    of the range below it). A smooth peak of curvature k with quantisation step q sits at its top
    value for at most 2 sqrt(2 q / k) of time, and the flanks' parabola tops out within about q of the
    run. Clipped: the run is CLIP_LENGTH_FACTOR times longer than that, or the parabola tops out
    CLIP_OVERSHOOT x (q + fit RMS) above the run (the signal runs into a limit with a slope), or the
    signal falls off the run in fewer than CLIP_MIN_FLANK samples. Runs at the record's ends are not
    judged; a clip within about 3 q of the true peak is not detectable. Returns (run length, level,
    reason) of the longest clipped run, or None.
    """
    y = sign * np.asarray(values, float)
    t = np.asarray(time_s, float)
    top = float(y.max())
    runs = [(a, b) for a, b in true_runs(y == top) if b - a >= CLIP_RUN and a > 0 and b < len(y)]
    if not runs:
        return None
    q = quantisation_step(y)
    dt = float(np.median(np.diff(t)))
    drop = max(CLIP_FLANK_DROP * float(np.ptp(y)), 5.0 * q)
    found = None
    for a, b in runs:
        reason = _judge_run(t, y, a, b, q, dt, drop)
        if reason is not None and (found is None or b - a > found[0]):
            found = (b - a, sign * top, reason)
    return found


def _flank(y: np.ndarray, edge: int, step: int, limit: int, floor: float) -> np.ndarray:
    """Indices beside a run, from ``edge`` outwards by ``step``, at most ``limit``, while y >= floor."""
    idx = np.arange(edge, edge + step * limit, step)
    idx = idx[(idx >= 0) & (idx < len(y))]
    below = np.flatnonzero(y[idx] < floor)
    return idx[: below[0]] if below.size else idx


def _judge_run(t: np.ndarray, y: np.ndarray, a: int, b: int, q: float, dt: float, drop: float) -> str | None:
    """The clipping reason for the flat run y[a:b] at the maximum, or None if a smooth peak explains it."""
    run = b - a
    level = float(y[a])
    limit = max(2 * run, 10)
    if a < CLIP_MIN_FLANK or b + CLIP_MIN_FLANK > len(y):
        return None  # too close to the record's ends to judge
    left = _flank(y, a - 1, -1, limit, level - drop)
    right = _flank(y, b, 1, limit, level - drop)
    if min(len(left), len(right)) < CLIP_MIN_FLANK:
        return f"falls by more than {drop:.3g} within {CLIP_MIN_FLANK} samples of it: a steep edge"
    idx = np.concatenate((left[::-1], right))
    centre = 0.5 * (t[a] + t[b - 1])
    scale = float(np.max(np.abs(t[idx] - centre)))
    s = (t[idx] - centre) / scale
    coef = np.polynomial.polynomial.polyfit(s, y[idx], 2)
    fit_rms = float(np.sqrt(np.mean((np.polynomial.polynomial.polyval(s, coef) - y[idx]) ** 2)))
    ends = ((t[a] - centre) / scale, (t[b - 1] - centre) / scale)
    at = [*ends]
    if coef[2] < 0.0:
        at.append(float(np.clip(-coef[1] / (2 * coef[2]), *ends)))
    overshoot = float(np.max(np.polynomial.polynomial.polyval(np.array(at), coef))) - level
    if overshoot > CLIP_OVERSHOOT * (q + fit_rms):
        return (f"the signal runs into it with a slope: its flanks extrapolate {overshoot:.3g} above it "
                f"(quantisation step {q:.3g})")
    curvature = -2.0 * coef[2] / scale**2
    if curvature <= 0.0:
        return None  # flanks within the noise of the run: no curvature to judge its length by
    smooth_run = 2.0 * np.sqrt(2.0 * q / curvature) / dt + 2.0
    if run > CLIP_LENGTH_FACTOR * smooth_run:
        return f"a smooth peak of that curvature would stay there for at most {smooth_run:.0f} samples"
    return None
