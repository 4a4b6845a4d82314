"""The waveform generators and input patterns on their own (pure numpy), and playback files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from pydantic import ValidationError
from pzdrig.service import input_patterns, waveforms
from pzdrig.service.sequence_motion import MultisineExcitation, RandomExcitation, TriangleExcitation
from pzdrig.service.sequences import Sequence, load_sequence_file

DT = 1e-3


def test_triangle_runs_at_constant_velocity_and_reverses_within_the_acceleration() -> None:
    triangle = TriangleExcitation(amplitude_mm=20, velocity_mm_s=100, acceleration_mm_s2=10_000, cycles=2, offset_mm=5)
    x = triangle.points(DT)
    assert x[0] == pytest.approx(0.005) and x[-1] == pytest.approx(0.005)
    assert x.max() == pytest.approx(0.025, abs=1e-9) and x.min() == pytest.approx(-0.015, abs=1e-6)
    velocity = np.diff(x) / DT
    acceleration = np.diff(velocity) / DT
    assert np.abs(acceleration).max() <= 10.0 * (1 + 1e-6)  # never beyond the reversal acceleration
    windows = triangle.constant_velocity_windows()
    assert len(windows) == 2 + 2 * 2  # out, 2 x (down, up), back
    for start_s, end_s, v in windows:
        inside = velocity[int(np.ceil(start_s / DT)) + 1: int(end_s / DT) - 1]
        assert len(inside) > 100 and np.allclose(inside, v, atol=1e-9) and abs(v) == pytest.approx(0.1)
    assert triangle.duration_s == pytest.approx((len(x) - 1) * DT, abs=DT)


def test_band_random_has_its_rms_its_band_and_its_seed() -> None:
    x = waveforms.band_random(2e-3, 1.0, 5.0, 20.0, seed=7, dt_s=DT, fade_s=0.0)
    assert np.sqrt(np.mean(x ** 2)) == pytest.approx(2e-3, rel=1e-9)
    power = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(len(x), DT)
    assert power[(f < 1.0) | (f > 5.0)].sum() < 1e-12 * power.sum()
    np.testing.assert_array_equal(x, waveforms.band_random(2e-3, 1.0, 5.0, 20.0, 7, DT, 0.0))
    assert not np.allclose(x, waveforms.band_random(2e-3, 1.0, 5.0, 20.0, 8, DT, 0.0))
    faded = RandomExcitation(rms_mm=2, band_low_hz=1, band_high_hz=5, duration_s=20, seed=7, fade_s=1).points(DT)
    assert faded[0] == 0.0 and faded[-1] == 0.0 and np.array_equal(faded[2000:-2000], x[2000:-2000])


def test_multisine_peaks_at_its_amplitude_with_its_frequencies() -> None:
    excitation = MultisineExcitation(amplitude_mm=3, f_min_hz=1, f_max_hz=8, count=4, duration_s=10, fade_s=0)
    np.testing.assert_allclose(excitation.frequencies(), [1, 2, 4, 8])
    x = excitation.points(DT)
    assert np.abs(x).max() == pytest.approx(3e-3)
    spectrum = np.abs(np.fft.rfft(x))
    f = np.fft.rfftfreq(len(x), DT)
    top = sorted(f[np.argsort(spectrum)[-4:]])
    np.testing.assert_allclose(top, [1, 2, 4, 8], atol=0.11)
    random_phases = MultisineExcitation(amplitude_mm=3, frequencies_hz=[1, 2, 4, 8], duration_s=10, phases="random",
                                        seed=1, fade_s=0).points(DT)
    assert np.abs(random_phases).max() == pytest.approx(3e-3) and not np.allclose(random_phases, x)
    with pytest.raises(ValidationError, match="either frequencies_hz or all of"):
        MultisineExcitation(amplitude_mm=1, duration_s=1, f_min_hz=1)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_a_playback_file_is_read_relative_to_the_sequence_file_and_resampled(tmp_path: Path, suffix: str) -> None:
    t = np.arange(0.0, 1.0, 0.004) + 3.0  # 250 Hz, from 3 s
    table = pa.table({"time_s": t, "displacement_mm": 5.0 * np.sin(2 * np.pi * t)})
    (tmp_path / "data").mkdir()
    if suffix == ".csv":
        table.to_pandas().to_csv(tmp_path / "data" / "road.csv", index=False)
    else:
        pq.write_table(table, tmp_path / "data" / "road.parquet")
    (tmp_path / "seq.yaml").write_text(
        f"name: p\nsteps:\n  - {{voltage_v: 0, excitation: {{kind: playback, file: data/road{suffix}}}}}\n")
    sequence = load_sequence_file(tmp_path / "seq.yaml")
    excitation = sequence.steps[0].excitation
    assert excitation.source_file == f"data/road{suffix}" and excitation.file is None
    x = excitation.points(DT)
    assert len(x) == 997  # 0 ... 0.996 s every 1 ms
    np.testing.assert_allclose(x[::4], 5e-3 * np.sin(2 * np.pi * t), atol=1e-12)
    # the stored sequence is self-contained: it validates again without the file
    again = Sequence.model_validate(sequence.model_dump(mode="json"))
    np.testing.assert_array_equal(again.steps[0].excitation.points(DT), x)


def test_prbs_is_maximal_length_and_telegraph_switches_on_its_dwell_grid() -> None:
    bits = input_patterns.prbs_bits(511 * 2, seed=5)
    assert bits[:511].sum() == 256 and np.array_equal(bits[:511], bits[511:])  # period 511, 256 ones
    commands = input_patterns.telegraph([0.0, 150.0], 0.05, 10.0, random=False, seed=5, resolution_s=DT)
    times = np.array([t for t, _ in commands])
    assert times[0] == 0.0 and np.allclose(np.round(times / 0.05) * 0.05, times) and np.diff(times).min() >= 0.05 - 1e-9
    assert {v for _, v in commands} == {0.0, 150.0} and all(a[1] != b[1] for a, b in zip(commands, commands[1:], strict=False))
    three = input_patterns.telegraph([0.0, 70.0, 150.0], 0.02, 10.0, random=True, seed=2, resolution_s=DT)
    assert {v for _, v in three} == {0.0, 70.0, 150.0} and np.diff([t for t, _ in three]).min() >= 0.02 - 1e-9
    assert three == input_patterns.telegraph([0.0, 70.0, 150.0], 0.02, 10.0, True, 2, DT)


def test_random_voltage_is_clipped_to_the_stack_range_on_its_command_grid() -> None:
    commands = input_patterns.band_random(100.0, 80.0, 10.0, 0.02, 20.0, seed=3, low_v=-20.0, high_v=150.0,
                                          resolution_s=DT)
    voltages = np.array([v for _, v in commands])
    assert voltages.max() == 150.0 and voltages.min() == -20.0  # clipped both ways
    times = np.array([t for t, _ in commands])
    assert np.allclose(np.round(times / 0.02) * 0.02, times, atol=1e-9) and len(commands) > 700  # repeats (clipped) dropped
    assert input_patterns.steps(5.0, [0.1, 0.2, 0.3], [5.0, 9.0, 9.0], DT) == [(0.0, 5.0), (0.2, 9.0)]
