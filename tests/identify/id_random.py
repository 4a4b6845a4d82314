"""Synthetic white-noise records for the identify tests: band-limited random displacement and random
input from a known model (``DamperModel.simulate``), written as CSV files with an input column plus a
manifest. A uniquely named module (not conftest) so that test modules and benches can import it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from pzdrig.identify.models import DamperModel, Scales

SCALES = Scales(force_n=1000.0, velocity_m_s=0.1, displacement_m=0.02)
TRUE_LAG_S = 0.01
INPUT_RANGE_V = (0.0, 2.0)


def spencer_truth(lag_s: float = TRUE_LAG_S) -> DamperModel:
    """A Spencer et al. (1997) model whose alpha, c0, c1 are linear in the input (0..2 V), with an input lag."""
    model = DamperModel.create("spencer", SCALES, list(INPUT_RANGE_V),
                               dependence={"alpha": "linear", "c0": "linear", "c1": "linear"}, input_lag_s=lag_s)
    model.values = {"alpha[u=0]": 100.0, "alpha[u=2]": 700.0, "c0[u=0]": 1000.0, "c0[u=2]": 3000.0, "k0": 2000.0,
                    "c1[u=0]": 20000.0, "c1[u=2]": 80000.0, "k1": 500.0, "A": 300.0, "gamma_frac": 0.5, "f0": 10.0}
    return model


def band_limited(rng: np.random.Generator, n: int, rate_hz: float, band_hz: tuple[float, float],
                 rms: float) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian noise band-limited to ``band_hz`` (flat spectrum inside, none outside) of RMS ``rms`` and
    its exact time derivative."""
    spectrum = rng.standard_normal(n // 2 + 1) + 1j * rng.standard_normal(n // 2 + 1)
    freqs = np.fft.rfftfreq(n, 1.0 / rate_hz)
    spectrum[(freqs < band_hz[0]) | (freqs > band_hz[1])] = 0.0
    x = np.fft.irfft(spectrum, n)
    dx = np.fft.irfft(spectrum * 2j * np.pi * freqs, n) * rate_hz / rate_hz
    scale = rms / np.std(x)
    return x * scale, dx * scale


def random_record(model: DamperModel, seed: int, duration_s: float = 30.0, rate_hz: float = 3000.0,
                  rms_m: float = 0.005, motion_band_hz: tuple[float, float] = (0.2, 5.0),
                  input_band_hz: float = 20.0, noise_frac: float = 0.01):
    """(t, x, v, F_noisy, u): random displacement (``rms_m`` in ``motion_band_hz``) and random input
    (mean 1 V, RMS 0.5 V up to ``input_band_hz``, clipped to 0..2 V); white force noise of RMS
    ``noise_frac`` x max|F|."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * rate_hz)
    t = np.arange(n) / rate_hz
    x, v = band_limited(rng, n, rate_hz, motion_band_hz, rms_m)
    u_noise, _ = band_limited(rng, n, rate_hz, (0.0, input_band_hz), 0.5)
    u = np.clip(1.0 + u_noise, *INPUT_RANGE_V)
    f = model.simulate(t, x, v, u)
    return t, x, v, f + noise_frac * np.max(np.abs(f)) * rng.standard_normal(n), u


def write_random_manifest(directory: Path, records: dict[str, tuple]) -> Path:
    """CSV files (time s, displacement mm, velocity mm/s, force N, input V) + a manifest with an input
    column and no constant level per test; returns the manifest path."""
    directory.mkdir(parents=True, exist_ok=True)
    lines = ['name = "white-noise"', "", "[input]", 'name = "voltage"', 'unit = "V"', "", "[format]", 'kind = "csv"',
             'columns = ["time", "displacement", "velocity", "force", "input"]',
             'units = { time = "s", displacement = "mm", velocity = "mm/s", force = "N", input = "V" }', ""]
    for name, (t, x, v, f, u) in records.items():
        pd.DataFrame({"time": t, "displacement": x * 1e3, "velocity": v * 1e3, "force": f, "input": u}).to_csv(
            directory / f"{name}.csv", index=False, float_format="%.7g")
        lines += ["[[tests]]", f'file = "{name}.csv"', ""]
    manifest = directory / "manifest.toml"
    manifest.write_text("\n".join(lines))
    return manifest
