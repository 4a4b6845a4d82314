"""Synthetic damper data for the identify tests: known models, short records, fixed seeds.

A uniquely named module (not conftest) so that test modules can import it in any pytest run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from pzdrig.identify.models import DamperModel, Scales
from scipy import signal

SCALES = Scales(force_n=1000.0, velocity_m_s=0.1, displacement_m=0.02)


def sine(amplitude_m: float, frequency_hz: float, cycles: float, points_per_cycle: int = 400):
    t = np.arange(int(cycles * points_per_cycle)) / (points_per_cycle * frequency_hz)
    w = 2 * np.pi * frequency_hz
    return t, amplitude_m * np.sin(w * t), amplitude_m * w * np.cos(w * t)


def force_noise(rng: np.random.Generator, n: int, rms_n: float, sample_rate_hz: float,
                corner_hz: float | None = None, order: int = 2) -> np.ndarray:
    """Load-cell noise (N) of RMS ``rms_n``: white, or band-limited by a causal Butterworth low-pass of
    ``order`` at ``corner_hz`` (order 1 = AR(1) at the sample rate), run in from 5 corner periods earlier."""
    if corner_hz is None or corner_hz >= 0.49 * sample_rate_hz:
        return rms_n * rng.standard_normal(n)
    lead = int(np.ceil(5 * sample_rate_hz / corner_hz))
    sos = signal.butter(order, corner_hz, fs=sample_rate_hz, output="sos")
    coloured = signal.sosfilt(sos, rng.standard_normal(n + lead))[lead:]
    return rms_n * coloured / np.sqrt(np.mean(coloured ** 2)) if n > 1 else rms_n * coloured


def synthetic_tests(model: DamperModel, conditions, noise_frac: float = 0.01, seed: int = 0, cycles: float = 4.0,
                    points_per_cycle: int = 400, noise_corner_hz: float | None = None, noise_order: int = 2,
                    force_quantum_n: float = 0.0, displacement_quantum_m: float = 0.0, oversample: int = 1):
    """[(name, t, x, v, F_noisy, u, amplitude, frequency)] for each (u, amplitude_m, frequency_hz).

    Force noise: RMS ``noise_frac`` x max|F| per test, white or band-limited (``force_noise``), then the
    force rounded to ``force_quantum_n`` and the displacement to ``displacement_quantum_m`` (the wire
    resolution, e.g. 1 N and 0.01 mm in the DBC; 0 = none). ``oversample`` > 1 simulates the model that
    many times finer and keeps every ``oversample``-th sample (closer to a continuous-time damper).
    """
    rng = np.random.default_rng(seed)
    out = []
    for u, amp, freq in conditions:
        t_fine, x_fine, v_fine = sine(amp, freq, cycles, points_per_cycle * oversample)
        f = model.simulate(t_fine, x_fine, v_fine, np.full_like(t_fine, u))[::oversample]
        t, x, v = t_fine[::oversample], x_fine[::oversample], v_fine[::oversample]
        uu = np.full_like(t, u)
        noise = force_noise(rng, len(t), noise_frac * np.max(np.abs(f)), points_per_cycle * freq,
                            noise_corner_hz, noise_order)
        f_noisy = f + noise
        if force_quantum_n > 0:
            f_noisy = force_quantum_n * np.round(f_noisy / force_quantum_n)
        if displacement_quantum_m > 0:
            x = displacement_quantum_m * np.round(x / displacement_quantum_m)
        out.append((f"u{u:g}_{amp * 1e3:g}mm_{freq:g}Hz", t, x, v, f_noisy, uu, amp, freq))
    return out


def write_manifest(directory: Path, tests, kind: str = "text", velocity: bool = True, units=None,
                   input_unit: str = "V") -> Path:
    """Write tests in the external-file format (mm, mm/s, N) plus a manifest; returns the manifest path."""
    units = units or {"time": "s", "displacement": "mm", "velocity": "mm/s", "force": "N"}
    columns = ["time", "displacement", "velocity", "force"] if velocity else ["time", "displacement", "force"]
    lines = ['name = "synthetic"', "", "[input]", 'name = "voltage"', f'unit = "{input_unit}"', "", "[format]",
             f'kind = "{kind}"', "columns = [" + ", ".join(f'"{c}"' for c in columns) + "]",
             "units = { " + ", ".join(f'{c} = "{units[c]}"' for c in columns) + " }", ""]
    for name, t, x, v, f, u, amp, freq in tests:
        data = {"time": t, "displacement": x * 1e3, "velocity": v * 1e3, "force": f}
        frame = pd.DataFrame({c: data[c] for c in columns})
        suffix = {"text": "txt", "csv": "csv", "parquet": "parquet"}[kind]
        file = directory / f"{name}.{suffix}"
        if kind == "text":
            np.savetxt(file, frame.to_numpy())
        elif kind == "csv":
            frame.to_csv(file, index=False)
        else:
            frame.to_parquet(file)
        lines += ["[[tests]]", f'file = "{file.name}"', f"input = {float(u[0])!r}", f"amplitude_mm = {float(amp * 1e3)!r}",
                  f"frequency_hz = {float(freq)!r}", ""]
    manifest = directory / "manifest.toml"
    manifest.write_text("\n".join(lines))
    return manifest


def write_run(directory: Path, tests, run_id: str = "run-0001", segment_rows: int = 700) -> Path:
    """Write tests as a pzdrig run directory (ARCHITECTURE.md 'Recorded runs'); returns the run dir."""
    run_dir = directory / run_id
    (run_dir / "samples").mkdir(parents=True)
    steps, frames = [], []
    t_offset = 0.0
    counter = 0
    for index, (_name, t, x, v, f, u, amp, freq) in enumerate(tests):
        n = len(t)
        frames.append(pd.DataFrame({
            "time_s": t + t_offset, "sample_counter": (np.arange(n) + counter) % 65536,
            "displacement_m": x, "velocity_m_s": v, "force_n": f, "voltage_v": u,
            "damper_temperature_c": np.full(n, 40.0 + index), "step": np.full(n, index, dtype=np.int64)}))
        steps.append({"index": index, "voltage_v": float(u[0]), "frequency_hz": freq, "amplitude_mm": amp * 1e3,
                      "offset_mm": 0.0, "cycles": 4, "start_time": t_offset, "stop_time": t_offset + t[-1],
                      "damper_temperature_c_start": 40.0 + index, "damper_temperature_c_end": 40.0 + index,
                      "samples": n})
        t_offset += t[-1] + 5.0
        counter += n
    samples = pd.concat(frames, ignore_index=True)
    for k, start in enumerate(range(0, len(samples), segment_rows)):
        samples.iloc[start:start + segment_rows].to_parquet(run_dir / "samples" / f"segment-{k:05d}.parquet")
    doc = {"start": {"uid": run_id, "pzdrig_version": "test", "operator": "tester"}, "descriptors": [],
           "steps": steps, "stop": {"exit_status": "success", "reason": "", "time": t_offset}}
    (run_dir / "run.json").write_text(json.dumps(doc))
    return run_dir


