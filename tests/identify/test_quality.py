"""Clipping check (identify.quality): quantisation- and curvature-aware, so clean peaks do not warn."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pzdrig.identify.dataset import TestRecord, load_manifest, load_sources
from pzdrig.identify.quality import CLIP_RUN, check_raw_record, clipped_extreme, quantisation_step, true_runs

SIM_RUN = Path(__file__).resolve().parents[2] / "sample_logs" / "characterisation-sim"
RATE_HZ = 1000.0
X_STEP_M = 1e-5  # 0.01 mm displacement quantisation
F_STEP_N = 0.1


def _quantise(values: np.ndarray, step: float) -> np.ndarray:
    return np.round(values / step) * step


def _record(amplitude_m: float, frequency_hz: float, cycles: float = 4.0, clip_x_m: float | None = None,
            force_limit_n: float | None = None, phase: float = 0.4) -> TestRecord:
    """A quantised sine test at 1 kHz with a damper-like force (tanh yield + viscous), optionally clipped."""
    t = np.arange(int(RATE_HZ * cycles / frequency_hz)) / RATE_HZ
    w = 2 * np.pi * frequency_hz
    x = amplitude_m * np.sin(w * t + phase) + 3e-4
    v = amplitude_m * w * np.cos(w * t + phase)
    f = 800.0 * np.tanh(v / 0.02) + 2000.0 * v + 15.0
    if clip_x_m is not None:
        x = np.minimum(x, clip_x_m)
    if force_limit_n is not None:
        f = np.clip(f, -force_limit_n, force_limit_n)
    return TestRecord(name="sine", time_s=t, displacement_m=_quantise(x, X_STEP_M), velocity_m_s=None,
                      force_n=_quantise(f, F_STEP_N), input_u=np.zeros_like(t), source="rig-42.csv")


def _clip_warnings(record: TestRecord) -> list[str]:
    return [w for w in check_raw_record(record) if "clipped" in w]


@pytest.mark.parametrize("amplitude_mm", [5.0, 22.0, 25.0])
@pytest.mark.parametrize("frequency_hz", [0.1, 1.0, 3.0])
def test_clean_quantised_sine_gives_no_clipping_warning(amplitude_mm, frequency_hz):
    record = _record(amplitude_mm * 1e-3, frequency_hz, cycles=2.0 if frequency_hz < 0.5 else 4.0)
    assert _clip_warnings(record) == []


def test_clean_22mm_1hz_sine_sits_at_its_maximum_longer_than_clip_run_yet_does_not_warn():
    record = _record(0.022, 1.0)
    x = record.displacement_m
    longest = max(b - a for a, b in true_runs(x == x.max()))
    assert longest >= CLIP_RUN  # the old fixed-run rule warned here
    assert _clip_warnings(record) == []


def test_sine_clipped_at_90_percent_warns_naming_file_and_column():
    warnings = _clip_warnings(_record(0.022, 1.0, clip_x_m=0.9 * 0.022 + 3e-4))
    assert len(warnings) == 1
    assert warnings[0].startswith("rig-42.csv: column 'displacement' looks clipped (")
    assert "0.0201" in warnings[0]  # the clip level, m


def test_force_saturated_at_load_cell_limit_warns():
    warnings = _clip_warnings(_record(0.022, 1.0, force_limit_n=1000.0))  # peak force ~1100 N
    assert [w for w in warnings if "column 'force'" in w and " at 1000;" in w]
    assert [w for w in warnings if "column 'force'" in w and " at -1000;" in w]
    assert not [w for w in warnings if "column 'displacement'" in w]


def test_long_plateau_of_a_coarsely_quantised_smooth_peak_is_not_clipping_but_a_flat_cut_is():
    # 0.1 mm steps on a 22 mm / 0.1 Hz sine: the smooth peak sits ~300 samples at its top value
    t = np.arange(20000) / RATE_HZ
    x = 0.022 * np.sin(2 * np.pi * 0.1 * t)
    smooth = _quantise(x, 1e-4)
    assert max(b - a for a, b in true_runs(smooth == smooth.max())) > 200
    assert clipped_extreme(t, smooth, 1.0) is None
    assert clipped_extreme(t, smooth, -1.0) is None
    cut = _quantise(np.minimum(x, 0.022 - 6e-4), 1e-4)  # 6 steps below the peak
    found = clipped_extreme(t, cut, 1.0)
    assert found is not None and found[1] == pytest.approx(0.0214)
    assert clipped_extreme(t, cut, -1.0) is None


def test_quantisation_step_ignores_float_round_off():
    values = np.array([0.1, 0.2, 0.1 + 0.2, 0.3, 0.5]) * 1e-3  # 0.1 + 0.2 != 0.3 in floats
    assert quantisation_step(values) == pytest.approx(1e-4)


def test_real_mr_damper_data_gives_no_clipping_warning(mr_damper_manifest):
    data = load_manifest(mr_damper_manifest)
    assert len(data.tests) == 20
    assert [w for t in data.tests for w in t.provenance.get("warnings", []) if "clipped" in w] == []


def test_simulated_rig_sample_log_gives_no_clipping_warning():
    if not (SIM_RUN / "run.json").is_file():
        pytest.skip(f"{SIM_RUN} is absent")
    data = load_sources([SIM_RUN])
    assert len(data.tests) == 8
    assert [w for t in data.tests for w in t.provenance.get("warnings", []) if "clipped" in w] == []
