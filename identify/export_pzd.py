"""The grey-box PZD model as a controller export (``pzdrig.controller-model/1``): its c_eq(U) map and the
document ``identify.export.load_controller_model`` reads.

c_eq(U) (N*s/m) is the model's energy per steady cycle / (pi omega A^2) under x = A sin(omega t) at a
constant command U, the stack first ramped from 0 V to U at rest (as a rig test would: virgin stack,
quasi-static approach). The inverse map U(c) is the monotone envelope of c_eq over a voltage grid.
The model's input dynamics are inside its kernel, so ``input_lag_s`` is 0.
"""

from __future__ import annotations

import math

import numpy as np
from pzdrig.identify import kernels
from pzdrig.identify.kernel_pzd import PZD_DECL
from pzdrig.identify.model_pzd import PARAM_NAMES, PZD_PARAMS, PzdModel, command_of

SCHEMA = "pzdrig.controller-model/1"
MODEL_NAME = PZD_DECL.name


def equivalent_damping(model: PzdModel, voltage_v: float, amplitude_m: float = 0.022, frequency_hz: float = 1.0,
                       cycles: int = 3, tick_s: float = 1e-3, approach_s: float = 0.5) -> float:
    """The model's c_eq (N*s/m) at a constant command: the last of ``cycles`` sine cycles."""
    n_app = int(approach_s / tick_s)
    n_cyc = int(round(1.0 / (frequency_hz * tick_s)))
    n = n_app + cycles * n_cyc + 1
    t = np.arange(n) * tick_s
    ts = np.clip(t - n_app * tick_s, 0.0, None)
    omega = 2 * math.pi * frequency_hz
    x = amplitude_m * np.sin(omega * ts)
    v = np.where(t >= n_app * tick_s, amplitude_m * omega * np.cos(omega * ts), 0.0)
    u = np.concatenate([np.linspace(0.0, voltage_v, n_app), np.full(n - n_app, float(voltage_v))])
    f = np.empty(n)
    kernels.simulate_records(model.coeffs(), t, x, v, u, np.array([0, n]), f)
    last = slice(n - n_cyc - 1, n)
    energy = float(np.sum(0.5 * (f[last][1:] + f[last][:-1]) * np.diff(x[last])))
    return energy / (math.pi * omega * amplitude_m**2)


def validity_from_records(records: list, power_fraction: float = 0.98) -> dict:
    """Validity ranges of a model identified from ``records``: peak |x - mean| and |v|, the command's
    range, and the band (Hz) holding ``power_fraction`` of the displacement power (its central part)."""
    amp = max(float(np.max(np.abs(np.asarray(r.displacement_m) - np.mean(r.displacement_m)))) for r in records)
    vel = max(float(np.max(np.abs(r.velocity_m_s))) for r in records)
    u = np.concatenate([command_of(r) for r in records])
    freqs, power = [], []
    for r in records:
        x = np.asarray(r.displacement_m, float) - np.mean(r.displacement_m)
        dt = float(np.median(np.diff(r.time_s)))
        freqs.append(np.fft.rfftfreq(len(x), dt)[1:])
        power.append(np.abs(np.fft.rfft(x))[1:] ** 2)
    f, p = np.concatenate(freqs), np.concatenate(power)
    order = np.argsort(f)
    cum = np.cumsum(p[order]) / np.sum(p)
    tail = 0.5 * (1.0 - power_fraction)
    band = [float(f[order][np.searchsorted(cum, tail)]), float(f[order][min(np.searchsorted(cum, 1.0 - tail),
                                                                           len(f) - 1)])]
    return {"amplitude_m": [0.0, amp], "velocity_m_s": [0.0, vel], "frequency_hz": band,
            "input": [float(u.min()), float(u.max())]}


def export_document(model: PzdModel, voltages_v: np.ndarray | None = None, amplitude_m: float = 0.022,
                    frequency_hz: float = 1.0, validity: dict | None = None, metrics: dict | None = None) -> dict:
    """The controller document of ``model`` (c_eq map at ``amplitude_m``, ``frequency_hz``)."""
    grid = np.linspace(-20.0, 150.0, 35) if voltages_v is None else np.asarray(voltages_v, float)
    c_eq = np.array([equivalent_damping(model, float(u), amplitude_m, frequency_hz) for u in grid])
    mono = np.maximum.accumulate(c_eq)
    # strictly increasing for the inverse map (flat stretches: keep the lowest voltage of each level)
    keep = np.concatenate([[True], np.diff(mono) > 1e-9 * mono[-1]])
    coeffs = model.coeffs()
    return {
        "schema": SCHEMA,
        "model": {"name": MODEL_NAME, "coeffs": coeffs.tolist(), "levels": [float(grid[0]), float(grid[-1])],
                  "dependence": {}, "fixed": {}, "values": {k: float(model.values[k]) for k in PARAM_NAMES},
                  "units": {s.name: s.unit for s in PZD_PARAMS}},
        "input": {"name": "stack_voltage_command", "unit": "V"},
        "input_lag_s": 0.0,
        "reference_condition": {"amplitude_m": amplitude_m, "frequency_hz": frequency_hz},
        "c_min_n_s_per_m": float(mono[0]), "u_at_c_min": float(grid[0]),
        "c_max_n_s_per_m": float(mono[-1]), "u_at_c_max": float(grid[int(np.argmax(mono))]),
        "inverse_map": {"input": grid[keep].tolist(), "c_eq_n_s_per_m": mono[keep].tolist(),
                        "direction": "increasing", "monotone_enforced": bool(np.any(mono != c_eq))},
        "c_eq_table": [{"input": float(u), "c_eq_n_s_per_m": float(c)} for u, c in zip(grid, c_eq, strict=True)],
        "validity": validity or {},
        "metrics": metrics or {},
        "warnings": [],
        "provenance": {"fit": {k: v for k, v in model.fit_info.items() if k != "message"}},
    }
