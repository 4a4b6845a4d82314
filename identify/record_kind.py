"""What kind of excitation a record holds: ``sine`` (periodic motion at a constant input), ``steps``
(the input jumps between a few levels and dwells on each) or ``random`` (anything else: band-limited
random motion or input, multisine, fast telegraph inputs, playback).

The kind decides the fit windows (steady cycles for sines, chunks covering the transients for the
others, ``identify.windows``) and the metrics (``identify.metrics``). It comes from the run's step
document when that names the excitation (``motion.kind``, ``input.kind``, see ARCHITECTURE.md) and
otherwise from the data: the motion is periodic when one sine explains at least ``PERIODIC_R2`` of the
displacement's variance over at least 2 cycles; the input is stepped when ``STEP_LEVELS_MAX`` levels
or fewer hold ``STEP_LEVEL_FRACTION`` of its samples and it dwells ``STEP_MIN_DWELL_S`` or more on a
level on average.
"""

from __future__ import annotations

import numpy as np

KINDS = ("sine", "steps", "random")
PERIODIC_R2 = 0.9
STEP_BINS = 40  # histogram bins over the input's 0.5..99.5 % range
STEP_LEVELS_MAX = 6
STEP_LEVEL_FRACTION = 0.85
STEP_MIN_DWELL_S = 0.02
RANDOM_MOTIONS = ("random", "multisine", "playback")
RANDOM_INPUTS = ("random", "telegraph")


def periodic_fraction(time_s: np.ndarray, displacement_m: np.ndarray, frequency_hz: float) -> float:
    """Share of the displacement's variance that one sine at ``frequency_hz`` explains (0..1)."""
    w = 2 * np.pi * frequency_hz
    t = np.asarray(time_s, float)
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(basis, displacement_m, rcond=None)
    resid = displacement_m - basis @ coef
    var = float(np.var(displacement_m))
    return 1.0 - float(np.var(resid)) / var if var > 0 else 0.0


def step_levels(input_u: np.ndarray) -> np.ndarray | None:
    """The levels of a stepped input (bin centres of its most populated histogram bins), or None when
    its samples are not concentrated on ``STEP_LEVELS_MAX`` levels or fewer."""
    u = np.asarray(input_u, float)
    lo, hi = np.percentile(u, [0.5, 99.5])
    if hi <= lo:
        return None
    counts, edges = np.histogram(np.clip(u, lo, hi), bins=STEP_BINS, range=(lo, hi))
    order = np.argsort(counts)[::-1]
    # a level spreads over two neighbouring bins when it sits on an edge: merge neighbours
    levels: list[float] = []
    held = 0
    used = np.zeros(STEP_BINS, bool)
    for i in order:
        if used[i] or len(levels) >= STEP_LEVELS_MAX:
            continue
        group = [j for j in (i - 1, i, i + 1) if 0 <= j < STEP_BINS and not used[j]]
        used[group] = True
        held += int(counts[group].sum())
        weights = counts[group].astype(float)
        centres = 0.5 * (edges[group] + edges[np.array(group) + 1])
        levels.append(float(np.average(centres, weights=weights)) if weights.sum() else float(centres[1]))
        if held >= STEP_LEVEL_FRACTION * len(u):
            return np.sort(np.array(levels))
    return None


def step_times(time_s: np.ndarray, input_u: np.ndarray, levels: np.ndarray, min_run: int = 3) -> np.ndarray:
    """Indices where a stepped input moves to another level (the first sample nearest the new level,
    runs shorter than ``min_run`` samples ignored)."""
    u = np.asarray(input_u, float)
    nearest = np.argmin(np.abs(u[:, None] - levels[None, :]), axis=1)
    changes = np.flatnonzero(np.diff(nearest)) + 1
    bounds = np.concatenate([[0], changes, [len(u)]])
    runs = [(int(a), int(b), int(nearest[a])) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    kept = [r for r in runs if r[1] - r[0] >= min_run]
    out = []
    for prev, cur in zip(kept[:-1], kept[1:], strict=True):
        if cur[2] != prev[2]:
            out.append(cur[0])
    return np.array(out, dtype=int)


def input_is_stepped(time_s: np.ndarray, input_u: np.ndarray) -> bool:
    levels = step_levels(input_u)
    if levels is None or len(levels) < 2:
        return False
    jumps = step_times(time_s, input_u, levels)
    duration = float(time_s[-1] - time_s[0])
    return len(jumps) > 0 and duration / (len(jumps) + 1) >= STEP_MIN_DWELL_S


def kind_from_documents(provenance: dict) -> str | None:
    """The kind a run's step document names (``motion``/``input`` kinds), else None."""
    motion = (provenance.get("motion") or {}).get("kind") if isinstance(provenance.get("motion"), dict) else None
    inp = (provenance.get("input") or {}).get("kind") if isinstance(provenance.get("input"), dict) else None
    if inp == "steps":
        return "steps"
    if inp in RANDOM_INPUTS or motion in RANDOM_MOTIONS:
        return "random"
    return None  # a periodic motion at a constant (or switched, ``voltage_switch``) input: the data say which


def detect_kind(time_s: np.ndarray, displacement_m: np.ndarray, input_u: np.ndarray, frequency_hz: float,
                input_varies: bool, provenance: dict | None = None, declared_sine: bool = False) -> str:
    """``sine``, ``steps`` or ``random`` (see the module docstring); a step document's kinds win, and
    a record declared a sine (a nominal frequency, e.g. a manifest's ``frequency_hz``) at a constant
    input is one (its cycles are then checked as for any sine)."""
    named = kind_from_documents(provenance or {})
    if named is not None:
        return named
    if declared_sine and not input_varies:
        return "sine"
    if input_varies and input_is_stepped(time_s, input_u):
        return "steps"
    cycles = frequency_hz * float(time_s[-1] - time_s[0])
    periodic = cycles >= 2 and periodic_fraction(time_s, displacement_m, frequency_hz) >= PERIODIC_R2
    return "sine" if periodic and not input_varies else "random"
