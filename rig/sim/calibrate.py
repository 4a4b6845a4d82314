"""Re-derive the default valve geometry so that c_eq(1 Hz, 22 mm, 40 degC) spans c_min..c_max.

Solves for the open gap and the stack's effective strain coefficient; prints the result. Run:
``python -m pzdrig.rig.sim.calibrate``. The defaults in damper.py / piezo.py are the output of this script.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
from pzdrig.rig.sim.damper import DamperParams, equivalent_damping_true
from pzdrig.rig.sim.piezo import PiezoParams
from scipy.optimize import least_squares

C_MIN_N_S_M = 750.0
C_MAX_N_S_M = 45_000.0


def calibrate(amplitude_m: float = 0.022, frequency_hz: float = 1.0, temperature_c: float = 40.0) -> dict:
    def residual(p: np.ndarray) -> np.ndarray:
        damper = dataclasses.replace(DamperParams(), valve_gap_open_m=p[0] * 1e-6)
        piezo = dataclasses.replace(PiezoParams(), strain_coefficient_m_per_v=p[1] * 1e-6)
        lo = equivalent_damping_true(
            -20.0, amplitude_m, frequency_hz, temperature_c, damper=damper, piezo=piezo
        )
        hi = equivalent_damping_true(
            150.0, amplitude_m, frequency_hz, temperature_c, damper=damper, piezo=piezo
        )
        return np.log([lo / C_MIN_N_S_M, hi / C_MAX_N_S_M])

    p0 = np.array([DamperParams().valve_gap_open_m * 1e6, PiezoParams().strain_coefficient_m_per_v * 1e6])
    sol = least_squares(residual, p0, bounds=([20.0, 0.1], [400.0, 2.0]), x_scale=[10.0, 0.1])
    return {
        "valve_gap_open_m": sol.x[0] * 1e-6,
        "strain_coefficient_m_per_v": sol.x[1] * 1e-6,
        "residual": sol.fun.tolist(),
    }


if __name__ == "__main__":
    print(json.dumps(calibrate()))
