"""Measure the physics' real-time factor and print the c_eq table. Run: ``python -m pzdrig.rig.sim.bench``.

Prints figures, then one JSON line. Real-time factor = simulated seconds per wall second, for the bare
kernel (one long call) and for the firmware's pattern (1 ms advance calls at 5 kHz sampling).
"""

from __future__ import annotations

import json
import time

from pzdrig.rig.sim.damper import equivalent_damping_true
from pzdrig.rig.sim.plant import Plant
from pzdrig.rig.sim.simulated_rig import warm_up

VOLTAGES_V = (-20.0, 0.0, 25.0, 50.0, 75.0, 100.0, 125.0, 150.0)


def _plant() -> Plant:
    plant = Plant()
    with plant.lock:
        plant.set_enabled(True)
        plant.set_sampling(5000.0)
        plant.set_amplifier(150.0, 10_000.0)
        plant.start_sine(0.022, 1.0, 0.0, 0, 0.02)
    return plant


def main() -> dict:
    warm_up()
    plant = _plant()
    t = time.perf_counter()
    plant.advance_to(20.0)
    bare = 20.0 / (time.perf_counter() - t)
    plant = _plant()
    t = time.perf_counter()
    for k in range(1, 10_001):
        with plant.lock:
            plant.advance_to(k * 1e-3)
    ticked = 10.0 / (time.perf_counter() - t)
    table = {v: equivalent_damping_true(v, 0.022, 1.0, 40.0) for v in VOLTAGES_V}
    print(f"real-time factor, one 20 s call at 20 kHz internal: {bare:.0f}x")
    print(f"real-time factor, 1 ms calls with 5 kHz sampling:    {ticked:.0f}x")
    print("c_eq at 1 Hz, 22 mm, 40 degC (voltage V -> N*s/m):")
    for v, c in table.items():
        print(f"  {v:7.1f} V  {c:9.0f}")
    result = {
        "realtime_factor_bare": round(bare, 1),
        "realtime_factor_1ms_ticks": round(ticked, 1),
        "c_eq_n_s_m": {f"{v:g}": round(c, 1) for v, c in table.items()},
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
