"""Controller export ``pzdrig.controller-model/1``: write it from a fit, read it back for control.

The schema is documented in identify/README.md. ``load_controller_model(path)`` returns a
``ControllerModel`` with c_min/c_max, the monotone inverse map ``input_for_damping(c)``, the input
dynamics (lag, rate limit) and the numba force stepper's coefficients (``identify.kernels.step``).
Exports written before the rate limit existed have no ``input_rate_limit_per_s`` field and
``coeffs[H.INPUT_RATE_LIMIT_PER_S] = 0`` (none): they load and run as before.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pzdrig.identify import kernels
from pzdrig.identify.errors import ModelFileError
from pzdrig.identify.models import DamperModel
from pzdrig.identify.preprocess import PreparedTest

if TYPE_CHECKING:
    from pzdrig.identify.input_lag import InputLagFit
from pzdrig.identify.summary import equivalent_damping, summarise_test

SCHEMA = "pzdrig.controller-model/1"
INVERSE_MAP_POINTS = 41


def model_c_eq(model: DamperModel, amplitude_m: float, frequency_hz: float, u: float, cycles: int = 3,
               points_per_cycle: int = 400) -> float:
    """Equivalent damping (N*s/m) of the model for x = X sin(wt) at input u, from the last cycle's energy."""
    w = 2 * np.pi * frequency_hz
    t = np.arange(cycles * points_per_cycle + 1) / (points_per_cycle * frequency_hz)
    x = amplitude_m * np.sin(w * t)
    v = amplitude_m * w * np.cos(w * t)
    force = model.simulate(t, x, v, np.full_like(t, u))
    last = slice(len(t) - points_per_cycle - 1, len(t))
    energy = float(np.sum(0.5 * (force[last][1:] + force[last][:-1]) * np.diff(x[last])))
    return equivalent_damping(energy, amplitude_m, frequency_hz)


def reference_condition(tests: list[PreparedTest]) -> dict:
    """The tested (amplitude, frequency) with the median velocity amplitude."""
    conds = sorted({(round(t.amplitude_m, 6), round(t.frequency_hz, 4)) for t in tests},
                   key=lambda c: c[0] * c[1])
    amp, freq = conds[(len(conds) - 1) // 2]
    return {"amplitude_m": amp, "frequency_hz": freq, "velocity_amplitude_m_s": 2 * np.pi * freq * amp}


def build_export(model: DamperModel, fit_dict: dict, tests: list[PreparedTest], input_name: str,
                 input_unit: str, provenance: list[dict], metrics: dict | None = None,
                 reference: dict | None = None, input_lag: InputLagFit | None = None,
                 heldout_tests: list[PreparedTest] | None = None) -> dict:
    """The controller-export document (JSON-able dict). ``input_lag``: the ``InputLagFit`` when the lag
    was identified from varying-input tests (they are left out of the c_eq table and the reference)."""
    from pzdrig import __version__

    all_tests = tests
    tests = [t for t in tests if not t.input_varies] or tests
    ref = reference or reference_condition(tests)
    u_lo, u_hi = model.levels[0], model.levels[-1]
    grid = np.linspace(u_lo, u_hi, INVERSE_MAP_POINTS) if u_hi > u_lo else np.array([u_lo])
    c_grid = np.array([model_c_eq(model, ref["amplitude_m"], ref["frequency_hz"], float(u)) for u in grid])
    increasing = bool(c_grid[-1] >= c_grid[0])
    mono = np.maximum.accumulate(c_grid) if increasing else np.minimum.accumulate(c_grid)
    enforced = bool(np.any(np.abs(mono - c_grid) > 1e-9 * np.abs(c_grid).max()))
    i_min, i_max = int(np.argmin(mono)), int(np.argmax(mono))
    table = []
    for t in tests + list(heldout_tests or []):
        s = summarise_test(t)
        table.append({"test": t.name, "input": t.level, "amplitude_m": t.amplitude_m,
                      "frequency_hz": t.frequency_hz, "nominal_amplitude_m": t.nominal_amplitude_m,
                      "nominal_frequency_hz": t.nominal_frequency_hz, "held_out": t not in tests,
                      "velocity_amplitude_m_s": s["velocity_amplitude_m_s"],
                      "c_eq_measured_n_s_per_m": s["c_eq_n_s_per_m"],
                      "c_eq_model_n_s_per_m": model_c_eq(model, t.amplitude_m, t.frequency_hz, t.level)})
    temps = [t.temperature_c for t in tests if t.temperature_c is not None]
    return {
        "schema": SCHEMA,
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "model": {"name": model.name, "levels": model.levels, "dependence": model.dependence,
                  "fixed": model.fixed, "parameters": fit_dict.get("parameters", []),
                  "values": model.values, "coeffs": model.coeffs().tolist(),
                  "kernel": "identify.kernels.step(state, coeffs, x_m, v_m_s, u, dt_s) -> force_n"},
        "input": {"name": input_name, "unit": input_unit, "min": u_lo, "max": u_hi},
        "input_lag_s": model.input_dynamics()[0],
        "input_rate_limit_per_s": model.input_dynamics()[1],
        "input_lag_identified": input_lag is not None,
        "input_lag_fit": input_lag.to_dict() if input_lag is not None else None,
        "reference_condition": ref,
        "c_min_n_s_per_m": float(mono[i_min]), "u_at_c_min": float(grid[i_min]),
        "c_max_n_s_per_m": float(mono[i_max]), "u_at_c_max": float(grid[i_max]),
        "inverse_map": {"input": grid.tolist(), "c_eq_n_s_per_m": mono.tolist(),
                        "direction": "increasing" if increasing else "decreasing",
                        "monotone_enforced": enforced},
        "c_eq_table": table,
        "validity": {
            "amplitude_m": [min(t.amplitude_m for t in all_tests), max(t.amplitude_m for t in all_tests)],
            "frequency_hz": [min(t.frequency_hz for t in all_tests), max(t.frequency_hz for t in all_tests)],
            "velocity_m_s": [0.0, max(t.velocity_amplitude_m_s for t in all_tests)],
            "temperature_c": [min(a for a, _ in temps), max(b for _, b in temps)] if temps else None,
            "input": [u_lo, u_hi],
        },
        "metrics": metrics or {},
        "warnings": list(fit_dict.get("warnings", [])),
        "provenance": {"pzdrig_version": __version__, "sources": provenance, "seed": fit_dict.get("seed")},
    }


def write_export(doc: dict, path: str | Path) -> None:
    Path(path).write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")


@dataclass
class ControllerModel:
    """What the onboard controller needs: c range, inverse map U(c), input lag and the force stepper."""

    name: str
    coeffs: np.ndarray
    c_min: float
    c_max: float
    u_at_c_min: float
    u_at_c_max: float
    input_lag_s: float
    map_input: np.ndarray
    map_damping: np.ndarray
    document: dict
    input_rate_limit_per_s: float = 0.0  # max |du_eff/dt| inside the kernel (input units/s); 0 = none

    def input_for_damping(self, c: float) -> float:
        """Control input U that gives equivalent damping c (N*s/m); c is clamped to [c_min, c_max]."""
        c = float(np.clip(c, self.c_min, self.c_max))
        order = np.argsort(self.map_damping, kind="stable")
        return float(np.interp(c, self.map_damping[order], self.map_input[order]))

    def make_state(self) -> np.ndarray:
        """A fresh state for ``kernels.step`` with this model's coefficients (its declared size)."""
        return kernels.make_state(self.name)

    def force_trace(self, time_s: np.ndarray, x_m: np.ndarray, v_m_s: np.ndarray, u: np.ndarray) -> np.ndarray:
        out = np.empty(len(time_s))
        kernels.simulate_records(self.coeffs, np.asarray(time_s, float), np.asarray(x_m, float),
                                 np.asarray(v_m_s, float), np.asarray(u, float), np.array([0, len(time_s)]), out)
        return out


def controller_model_from_dict(doc: dict, source: str = "<dict>") -> ControllerModel:
    if doc.get("schema") != SCHEMA:
        raise ModelFileError(f"{source}: field 'schema' is {doc.get('schema')!r}, expected {SCHEMA!r}")
    try:
        inv = doc["inverse_map"]
        return ControllerModel(
            name=doc["model"]["name"], coeffs=np.ascontiguousarray(doc["model"]["coeffs"], dtype=np.float64),
            c_min=float(doc["c_min_n_s_per_m"]), c_max=float(doc["c_max_n_s_per_m"]),
            u_at_c_min=float(doc["u_at_c_min"]), u_at_c_max=float(doc["u_at_c_max"]),
            input_lag_s=float(doc["input_lag_s"]), map_input=np.asarray(inv["input"], float),
            map_damping=np.asarray(inv["c_eq_n_s_per_m"], float), document=doc,
            input_rate_limit_per_s=float(doc.get("input_rate_limit_per_s", 0.0)))
    except KeyError as exc:
        raise ModelFileError(f"{source}: missing field {exc}") from None


def load_controller_model(path: str | Path) -> ControllerModel:
    """Read a ``pzdrig.controller-model/1`` JSON file."""
    text = Path(path).read_text()
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{path}: not JSON: {exc}") from None
    return controller_model_from_dict(doc, str(path))


def model_from_export(doc: dict) -> DamperModel:
    """Rebuild the DamperModel (for ``pzdrig predict``) from an export document."""
    from pzdrig.identify.models import Scales

    m = doc["model"]
    model = DamperModel.create(m["name"], Scales(1.0, 1.0, 1.0), m["levels"], dependence=m["dependence"],
                               fixed=m["fixed"], input_lag_s=doc["input_lag_s"],
                               input_rate_limit_per_s=float(doc.get("input_rate_limit_per_s", 0.0)))
    model.values = {k: float(v) for k, v in m["values"].items()}
    return model
