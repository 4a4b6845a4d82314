"""Exports of a run's samples: CSV (streamed per segment), Parquet, MDF4 (asammdf); loop summaries.

Exported columns (SI, unit in the name): time_s, displacement_m, velocity_m_s, force_n, voltage_v,
damper_temperature_c, step, stack_voltage_v, stack_current_a, displacement_setpoint_m, voltage_command_v
(the last four NaN/empty where the run had no monitor or predates them).
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from pzdrig.service.storage.run_store import SAMPLES_DIR, read_run_samples
from pzdrig.service.storage.segments import SAMPLE_SCHEMA, segment_paths

EXPORT_COLUMNS = ("time_s", "displacement_m", "velocity_m_s", "force_n", "voltage_v", "damper_temperature_c",
                  "step", "stack_voltage_v", "stack_current_a", "displacement_setpoint_m", "voltage_command_v")
MDF_UNITS = {"displacement_m": "m", "velocity_m_s": "m/s", "force_n": "N", "voltage_v": "V",
             "damper_temperature_c": "degC", "step": "", "stack_voltage_v": "V", "stack_current_a": "A",
             "displacement_setpoint_m": "m", "voltage_command_v": "V"}


def export_table(directory: Path) -> pa.Table:
    return read_run_samples(directory).select(list(EXPORT_COLUMNS))


def iter_csv(directory: Path) -> Iterator[bytes]:
    """CSV text, one chunk per segment (constant memory for long runs)."""
    yield (",".join(EXPORT_COLUMNS) + "\n").encode()
    for path in segment_paths(directory / SAMPLES_DIR):
        frame = pq.read_table(path, schema=SAMPLE_SCHEMA).select(list(EXPORT_COLUMNS)).to_pandas()
        yield frame.to_csv(index=False, header=False, float_format="%.9g").encode()


def parquet_bytes(directory: Path) -> bytes:
    buffer = io.BytesIO()
    pq.write_table(export_table(directory), buffer)
    return buffer.getvalue()


def write_mf4(directory: Path, target: Path) -> Path:
    """MDF 4.10 file with one channel per exported column over the ``time_s`` master."""
    from asammdf import MDF, Signal

    table = export_table(directory)
    time_s = table.column("time_s").to_numpy()
    mdf = MDF(version="4.10")
    signals = [Signal(samples=table.column(name).to_numpy(zero_copy_only=False), timestamps=time_s, name=name,
                      unit=unit) for name, unit in MDF_UNITS.items()]
    if signals and len(time_s):
        mdf.append(signals, comment="pzdrig run export (SI units)")
    mdf.save(target, overwrite=True)
    mdf.close()
    return target


def loop_summary(table: pa.Table) -> list[dict]:
    """Per step: samples, voltage, dissipated energy |closed integral F dx| (J) and c_eq (N s/m)."""
    if table.num_rows == 0:
        return []
    step = table.column("step").to_numpy()
    x = table.column("displacement_m").to_numpy()
    v = table.column("velocity_m_s").to_numpy()
    force = table.column("force_n").to_numpy()
    time_s = table.column("time_s").to_numpy()
    voltage = table.column("voltage_v").to_numpy()
    summaries = []
    for index in np.unique(step):
        mask = step == index
        xs, vs, fs, ts = x[mask], v[mask], force[mask], time_s[mask]
        energy_j = abs(float(np.trapezoid(fs * vs, ts))) if len(ts) > 1 else 0.0
        amplitude_m = (float(xs.max()) - float(xs.min())) / 2.0 if len(xs) else 0.0
        duration_s = float(ts[-1] - ts[0]) if len(ts) > 1 else 0.0
        summaries.append({"step": int(index), "samples": int(mask.sum()),
                          "voltage_v": float(np.nanmean(voltage[mask])) if np.isfinite(voltage[mask]).any() else None,
                          "duration_s": duration_s, "amplitude_m": amplitude_m, "energy_j": energy_j,
                          "peak_force_n": float(np.abs(fs).max()), "peak_velocity_m_s": float(np.abs(vs).max())})
    return summaries


def equivalent_damping(energy_per_cycle_j: float, amplitude_m: float, frequency_hz: float) -> float:
    """c_eq = E_cycle / (pi * omega * A^2), N s/m."""
    omega = 2.0 * math.pi * frequency_hz
    return energy_per_cycle_j / (math.pi * omega * amplitude_m ** 2)
