"""Capture (one class): warm-up discard, exact recording window, counter wrap, gaps, duplicates."""

from __future__ import annotations

from pathlib import Path

from pzdrig.rig.records import Sample
from pzdrig.service.engine.capture import Capture
from pzdrig.service.storage.segments import SegmentWriter, read_samples


def feed(capture: Capture, counters: list[int], t0: float = 100.0) -> None:
    for i, counter in enumerate(counters):
        capture.on_sample(Sample(counter % 65536, t0 + i * 1e-3, 0.001 * i, 0.01, float(i)))


def test_window_discards_warmup_and_records_exactly(tmp_path: Path) -> None:
    writer = SegmentWriter(tmp_path / "samples", flush_period_s=1.0)
    capture = Capture(writer, sample_rate_hz=1000.0)
    capture.voltage_v, capture.damper_temperature_c = 42.0, 30.0
    window = capture.begin_step(3, discard_samples=10, record_samples=25, not_before_s=100.005)
    feed(capture, list(range(65530, 65530 + 60)))  # wraps at 65536
    writer.close()
    table = read_samples(tmp_path / "samples").to_pandas()
    assert window.done.is_set() and window.recorded == 25 and window.discarded == 10
    assert len(table) == 25
    assert table["sample_counter"].iloc[0] == (65530 + 5 + 10) % 65536  # 5 before not_before, 10 warm-up
    assert (table["step"] == 3).all() and (table["voltage_v"] == 42.0).all()
    assert table["time_s"].diff().dropna().round(9).eq(0.001).all()  # rig clock across the wrap
    assert capture.gaps == type(capture.gaps)()


def test_counter_gaps_are_recorded_and_duplicates_ignored(tmp_path: Path) -> None:
    writer = SegmentWriter(tmp_path / "samples", flush_period_s=1.0)
    capture = Capture(writer, sample_rate_hz=1000.0)
    capture.begin_step(0, 0, 1000, not_before_s=0.0)
    feed(capture, [0, 1, 2, 2, 5, 6, 106])
    writer.close()
    gaps = capture.take_gaps()
    assert [(g.after_counter, g.missing) for g in gaps] == [(2, 2), (6, 99)]
    table = read_samples(tmp_path / "samples").to_pandas()
    assert table["sample_counter"].tolist() == [0, 1, 2, 5, 6, 106]  # the duplicate 2 is dropped
    assert table["time_s"].tolist()[:5] == [0.0, 0.001, 0.002, 0.005, 0.006]
    assert capture.take_gaps() == []


def test_no_window_records_nothing(tmp_path: Path) -> None:
    writer = SegmentWriter(tmp_path / "samples", flush_period_s=1.0)
    capture = Capture(writer, sample_rate_hz=500.0)
    feed(capture, list(range(100)))
    writer.close()
    assert writer.rows_written == 0 and capture.samples_seen == 100
