"""Per-test and per-level summaries: c_eq from the energy per cycle, peak force against peak velocity,
and the cycle-averaged force-velocity characteristic."""

from __future__ import annotations

import numpy as np
from pzdrig.identify.preprocess import PreparedTest, cycle_energy

FV_BINS = 24


def equivalent_damping(energy_j: float, amplitude_m: float, frequency_hz: float) -> float:
    """c_eq = E / (pi * omega * X^2) (N*s/m): the viscous damping that dissipates the same energy."""
    return energy_j / (np.pi * 2 * np.pi * frequency_hz * amplitude_m ** 2)


def summarise_test(test: PreparedTest) -> dict:
    """c_eq (mean and spread over steady cycles), peaks, and the cycle-averaged F-v curve of one test."""
    c_eq = []
    for k in test.steady:
        sl = test.cycle_slice(k)
        x = test.displacement_m[sl]
        energy = cycle_energy(np.append(x, test.displacement_m[sl.stop]) if sl.stop < len(test.time_s) else x,
                              np.append(test.force_n[sl], test.force_n[sl.stop]) if sl.stop < len(test.time_s)
                              else test.force_n[sl])
        c_eq.append(equivalent_damping(energy, 0.5 * np.ptp(x), test.frequency_hz))
    sl = test.steady_slice
    v = test.velocity_m_s[sl]
    f = test.force_n[sl]
    accel = np.gradient(v)
    edges = np.linspace(v.min(), v.max(), FV_BINS + 1)
    centres = 0.5 * (edges[1:] + edges[:-1])
    branches = {}
    for label, sel in (("accelerating", accel >= 0), ("decelerating", accel < 0)):
        idx = np.digitize(v[sel], edges[1:-1])
        means = [float(np.mean(f[sel][idx == b])) if np.any(idx == b) else None for b in range(FV_BINS)]
        branches[label] = means
    return {
        "test": test.name, "input": test.level, "amplitude_m": test.amplitude_m, "frequency_hz": test.frequency_hz,
        "nominal_frequency_hz": test.nominal_frequency_hz,
        "velocity_amplitude_m_s": float(np.max(np.abs(v))), "peak_force_n": float(np.max(np.abs(f))),
        "c_eq_n_s_per_m": float(np.mean(c_eq)), "c_eq_cycle_spread": float(np.std(c_eq) / abs(np.mean(c_eq)))
        if np.mean(c_eq) else 0.0,
        "steady_cycles": len(test.steady), "force_offset_n": float(f.mean()),
        "fv_curve": {"velocity_m_s": centres.tolist(), **{f"force_n_{k}": b for k, b in branches.items()}},
    }


def level_summaries(tests: list[PreparedTest]) -> list[dict]:
    """Per control level: the tests' c_eq and peak force against peak velocity, sorted by velocity."""
    out = []
    for u in sorted({t.level for t in tests}):
        rows = sorted((summarise_test(t) for t in tests if t.level == u), key=lambda r: r["velocity_amplitude_m_s"])
        out.append({"input": u, "tests": [r["test"] for r in rows],
                    "c_eq_n_s_per_m": [r["c_eq_n_s_per_m"] for r in rows],
                    "peak_velocity_m_s": [r["velocity_amplitude_m_s"] for r in rows],
                    "peak_force_n": [r["peak_force_n"] for r in rows]})
    return out
