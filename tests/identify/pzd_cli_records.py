"""Short simulated-PZD records (``rig.sim.records``, offline) written as a CSV manifest for the CLI tests:
columns time (s), displacement (mm), velocity (mm/s), force (N), input (the measured stack voltage, V),
input_command (the commanded voltage, V)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from pzdrig.rig.sim import records as rec


def short_pzd_records(duration_s: float = 2.0, seed: int = 4) -> list[rec.PzdRecord]:
    """Random motion under a random telegraph command (10 ms dwell), -20 <-> 150 V steps on a 0.15 m/s
    triangle and a 1.5 Hz sine at 60 V (3 s), sensor noise on."""
    x = rec.random_displacement(0.005, 0.2, 10.0, duration_s, seed, 1e-3)
    u = rec.telegraph_voltage(duration_s, seed + 1, 0.01)
    out = [rec.simulate_record("random", x, u, noise_seed=seed)]
    x, u, _ = rec.step_voltage_on_triangle(0.02, 0.15, rec.VOLTAGE_MIN_V, rec.VOLTAGE_MAX_V)
    out.append(rec.simulate_record("steps", x, u, noise_seed=seed + 1))
    x = rec.sine_displacement(0.01, 1.5, 3.0)
    out.append(rec.simulate_record("sine", x, np.full(len(x), 60.0), noise_seed=seed + 2))
    return out


def write_pzd_manifest(directory: Path, records: list[rec.PzdRecord], unit: str = "V") -> Path:
    """One CSV per record + manifest.toml (input and input_command in ``unit``); the manifest's path."""
    directory.mkdir(parents=True, exist_ok=True)
    lines = ['name = "pzd-sim"', "", "[input]", 'name = "stack_voltage"', f'unit = "{unit}"', "", "[format]",
             'kind = "csv"', 'columns = ["time", "displacement", "velocity", "force", "input", "input_command"]',
             'units = { time = "s", displacement = "mm", velocity = "mm/s", force = "N", '
             f'input = "{unit}", input_command = "{unit}" }}', ""]
    for i, r in enumerate(records):
        pd.DataFrame({"time": r.time_s, "displacement": r.displacement_m * 1e3, "velocity": r.velocity_m_s * 1e3,
                      "force": r.force_n, "input": r.stack_voltage_v, "input_command": r.voltage_command_v}).to_csv(
            directory / f"record-{i}.csv", index=False, float_format="%.7g")
        lines += ["[[tests]]", f'file = "record-{i}.csv"', ""]
    manifest = directory / "manifest.toml"
    manifest.write_text("\n".join(lines))
    return manifest
