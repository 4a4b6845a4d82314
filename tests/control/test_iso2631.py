"""ISO 2631-1 weightings against the standard's tabulated factors; the 1985 exposure-time table."""

from __future__ import annotations

import numpy as np
import pytest
from pzdrig.control import iso2631

# ISO 2631-1:1997, Table 3 (principal weightings, factors x 1000), one-third-octave bands 0.5..80 Hz.
# The table is computed at the exact band centres 10^(n/10) Hz, n = -3..19.
BAND_N = np.arange(-3, 20)
NOMINAL_HZ = np.array(
    [0.5, 0.63, 0.8, 1, 1.25, 1.6, 2, 2.5, 3.15, 4, 5, 6.3, 8, 10, 12.5, 16, 20, 25, 31.5, 40, 50, 63, 80]
)
TABLE3_WK = (
    np.array(
        [
            418,
            459,
            477,
            482,
            484,
            494,
            531,
            631,
            804,
            967,
            1039,
            1054,
            1036,
            988,
            902,
            768,
            636,
            513,
            405,
            314,
            246,
            186,
            132,
        ]
    )
    / 1000.0
)
TABLE3_WD = (
    np.array(
        [
            853,
            944,
            992,
            1011,
            1008,
            968,
            890,
            776,
            642,
            512,
            409,
            323,
            253,
            212,
            161,
            125,
            100,
            80.0,
            63.2,
            49.4,
            38.8,
            29.5,
            21.1,
        ]
    )
    / 1000.0
)


@pytest.mark.parametrize(("name", "table"), [("Wk", TABLE3_WK), ("Wd", TABLE3_WD)])
@pytest.mark.parametrize("freqs", [10.0 ** (BAND_N / 10.0), NOMINAL_HZ], ids=["exact-centres", "nominal"])
def test_weighting_matches_iso2631_table3_within_half_db(name, table, freqs) -> None:
    err_db = 20 * np.log10(iso2631.weighting(name, freqs) / table)
    assert np.abs(err_db).max() <= 0.5, dict(
        zip(NOMINAL_HZ.tolist(), np.round(err_db, 3).tolist(), strict=True)
    )


def test_weighting_shape_and_errors() -> None:
    assert iso2631.weighting("Wk", 6.3) == pytest.approx(1.054, rel=0.01)  # Wk peak band
    assert isinstance(iso2631.weighting("Wd", 1.0), float)
    with pytest.raises(ValueError, match="Wx"):
        iso2631.weighting("Wx", 1.0)


def test_digital_filter_rms_of_a_sine_equals_the_analog_weighting() -> None:
    fs = 1000.0
    t = np.arange(0, 20, 1 / fs)
    for f in (1.0, 2.25, 8.0, 40.0):
        a = np.sqrt(2) * np.sin(2 * np.pi * f * t)  # 1 m/s^2 r.m.s.
        aw = iso2631.weighted_rms(a, fs, "Wk", settle_s=10.0)
        assert aw == pytest.approx(iso2631.weighting("Wk", f), rel=0.01)


def test_vdv_of_a_sine() -> None:
    fs, f, dur = 1000.0, 5.0, 10.0
    t = np.arange(0, dur, 1 / fs)
    a = np.sin(2 * np.pi * f * t)
    w = iso2631.weighting("Wk", f)
    # fourth-power mean of a sine is 3/8: VDV = w * (3/8 * T)^(1/4); the filter start transient is small
    assert iso2631.vdv(a, fs) == pytest.approx(w * (3 / 8 * dur) ** 0.25, rel=0.02)


def test_reduced_comfort_exposure_time_interpolates_the_1985_table() -> None:
    # table points (4-8 Hz): 8 h at FDP 0.315 / 3.15 = 0.1 m/s^2, 1 h at 1.18 / 3.15
    assert iso2631.reduced_comfort_exposure_h(0.1) == pytest.approx(8.0)
    assert iso2631.reduced_comfort_exposure_h(1.18 / 3.15) == pytest.approx(1.0)
    # log-log interpolation between 4 h and 8 h
    a = np.exp(0.5 * (np.log(0.53 / 3.15) + np.log(0.1)))
    assert iso2631.reduced_comfort_exposure_h(a) == pytest.approx(np.sqrt(32.0))
    assert iso2631.reduced_comfort_exposure_h(10.0) == pytest.approx(1 / 60)  # clipped at 1 min
    # a 2.25 Hz sine: the 1985 vertical boundary is sqrt(4/2.25) higher than at 4-8 Hz
    fs = 1000.0
    t = np.arange(0, 40, 1 / fs)
    a_rms = iso2631.reduced_comfort_boundary_m_s2(8.0, 2.25)
    assert a_rms == pytest.approx(0.1 * np.sqrt(4 / 2.25))
    acc = np.sqrt(2) * a_rms * np.sin(2 * np.pi * 2.25 * t)
    assert iso2631.exposure_time_h(acc, fs) == pytest.approx(8.0, rel=0.02)
