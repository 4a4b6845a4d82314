"""The struct-based SAMPLE and SAMPLE_MONITOR decoders equal cantools decoding (scaled to SI) over the whole range."""

from __future__ import annotations

import numpy as np
import pytest
from pzdrig.rig.protocol.codec import ByteAlignedDecoder, SampleDecoder, SampleMonitorDecoder
from pzdrig.rig.protocol.dbc import load_database


def test_sample_decoder_matches_cantools_on_random_and_extreme_frames():
    rng = np.random.default_rng(7)
    payloads = [bytes(rng.integers(0, 256, 8, dtype=np.uint8)) for _ in range(2000)]
    payloads += [bytes([0x00, 0x00, 0x00, 0x80, 0x00, 0x80, 0x00, 0x80]), bytes([0xFF] * 8), bytes(8),
                 bytes([0xFF, 0xFF, 0xFF, 0x7F, 0xFF, 0x7F, 0xFF, 0x7F])]
    message = load_database().get_message_by_name("SAMPLE")
    decoder = SampleDecoder()
    for data in payloads:
        reference = message.decode(data, scaling=True)
        counter, displacement_m, velocity_m_s, force_n = decoder.decode(data)
        assert counter == reference["sample_counter"]
        assert displacement_m == pytest.approx(reference["displacement_mm"] * 1e-3, rel=1e-12, abs=1e-15)
        assert velocity_m_s == pytest.approx(reference["velocity_mm_s"] * 1e-3, rel=1e-12, abs=1e-15)
        assert force_n == pytest.approx(reference["force_n"], rel=1e-12)


def test_sample_monitor_decoder_matches_cantools_on_random_and_extreme_frames():
    rng = np.random.default_rng(11)
    payloads = [bytes(rng.integers(0, 256, 8, dtype=np.uint8)) for _ in range(2000)]
    payloads += [bytes([0x00, 0x00, 0x00, 0x80, 0x00, 0x80, 0x00, 0x80]), bytes([0xFF] * 8), bytes(8),
                 bytes([0xFF, 0xFF, 0xFF, 0x7F, 0xFF, 0x7F, 0xFF, 0x7F])]
    message = load_database().get_message_by_name("SAMPLE_MONITOR")
    decoder = SampleMonitorDecoder()
    extremes = set()
    for data in payloads:
        reference = message.decode(data, scaling=True)
        counter, voltage_v, current_a, setpoint_m = decoder.decode(data)
        assert counter == reference["sample_counter"]
        assert voltage_v == pytest.approx(reference["stack_voltage_v"], rel=1e-12, abs=1e-15)
        assert current_a == pytest.approx(reference["stack_current_a"], rel=1e-12, abs=1e-15)
        assert setpoint_m == pytest.approx(reference["displacement_setpoint_mm"] * 1e-3, rel=1e-12, abs=1e-15)
        extremes.add(round(current_a, 4))
    assert {-3.2768, 3.2767} <= extremes  # the signed 16-bit ends, 0.0001 A each


def test_non_byte_aligned_message_is_refused():
    with pytest.raises(ValueError, match="WAVEFORM_CMD"):
        ByteAlignedDecoder(load_database().get_message_by_name("WAVEFORM_CMD"))


def test_wrong_length_raises():
    import struct

    with pytest.raises(struct.error):
        SampleDecoder().decode(b"\x00\x01")
