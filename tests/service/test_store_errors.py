"""Each store of a run on a real full filesystem (a small tmpfs): the error names the store and the
errno text, is handed to ``on_error``, and what was written before stays readable."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import can
import numpy as np
import pytest
from pzdrig.service.engine.can_log import FrameTap
from pzdrig.service.storage.can_log_file import open_can_log
from pzdrig.service.storage.durable import StoreWriteError
from pzdrig.service.storage.run_store import RUN_JSON, RunJsonWriter
from pzdrig.service.storage.segments import SegmentWriter, read_samples

from tests.service.small_fs import grow_tmpfs, small_tmpfs


class Errors:
    """Collects what an ``on_error`` callback receives."""

    def __init__(self) -> None:
        self.items: list[BaseException] = []
        self.event = threading.Event()

    def __call__(self, error: BaseException) -> None:
        self.items.append(error)
        self.event.set()


def frame(i: int) -> can.Message:
    return can.Message(arbitration_id=0x100 + i % 7, data=(i % (1 << 32)).to_bytes(4, "little") + bytes(4),
                       timestamp=1.7e9 + i * 1e-4, is_extended_id=False)


@pytest.mark.parametrize("suffix", ["blf", "asc"])
def test_can_log_on_a_full_disk_reports_and_stays_readable_to_its_last_flush(tmp_path: Path, suffix: str) -> None:
    with small_tmpfs(tmp_path / "fs", "64k") as fs:
        path = fs / f"can.{suffix}"
        log = open_can_log(path)
        errors = Errors()
        tap = FrameTap(drain_period_s=0.005, commit_period_s=0.01)
        tap.attach(log, on_error=errors)
        sent = 0
        deadline = time.monotonic() + 30.0
        for _ in range(50):  # a first commit before the disk fills (else the very first commit may be the one to fail)
            tap.on_message_received(frame(sent))
            sent += 1
        while log.frames_committed == 0:
            assert time.monotonic() < deadline, "no commit of the first frames"
            time.sleep(0.005)
        while not errors.event.is_set():
            for _ in range(200):
                tap.on_message_received(frame(sent))
                sent += 1
            time.sleep(0.002)
            assert time.monotonic() < deadline, "the disk never filled"
        tap.close()
        (error,) = errors.items
        assert isinstance(error, StoreWriteError)
        assert str(error) == f"disk full writing CAN log {path}: No space left on device"
        frames = list(can.LogReader(str(path)))
        assert 0 < log.frames_committed <= len(frames) < sent
        for i, message in enumerate(frames):  # the file holds the frames sent, in order, whole
            assert (message.arbitration_id, bytes(message.data)) == (frame(i).arbitration_id, bytes(frame(i).data))


def test_run_json_on_a_full_disk_reports_and_keeps_the_last_version(tmp_path: Path) -> None:
    with small_tmpfs(tmp_path / "fs", "16k") as fs:
        errors = Errors()
        writer = RunJsonWriter(fs / "run", on_error=errors)
        writer("start", {"uid": "s", "run_id": "r1"})
        writer("fault", {"code": "BIG", "reason": "x" * 64_000})  # does not fit
        (error,) = errors.items
        assert str(error) == f"disk full writing run.json {fs / 'run' / RUN_JSON}: No space left on device"
        assert json.loads((fs / "run" / RUN_JSON).read_text()) == {
            "start": {"uid": "s", "run_id": "r1"}, "descriptors": [], "steps": [], "faults": [], "stop": None}
        assert not list((fs / "run").glob("*.tmp"))
        with pytest.raises(StoreWriteError, match="run.json"):  # without on_error the error is raised
            RunJsonWriter(fs / "run")("fault", {"code": "BIG", "reason": "x" * 64_000})


def row(i: int, step: int = 0) -> tuple:
    return (i / 1000.0, i % (1 << 16), 0.001 * i, 0.0, 10.0, 50.0, 40.0, step, 50.0, 0.0, 0.001 * i, 50.0)


def test_segment_write_error_keeps_the_rows_and_a_later_flush_writes_them_without_a_hole(tmp_path: Path) -> None:
    with small_tmpfs(tmp_path / "fs", "256k") as fs:
        errors = Errors()
        writer = SegmentWriter(fs / "samples", flush_period_s=1.0, on_error=errors)
        appended = 0
        with pytest.raises(StoreWriteError, match="disk full writing segment .*: No space left on device"):
            while True:
                for _ in range(5000):
                    writer.append(row(appended))
                    appended += 1
                writer.flush()
        assert errors.items and writer.error is errors.items[0]
        written = writer.rows_written
        assert read_samples(fs / "samples").num_rows == written and writer.rows_pending == appended - written
        assert not list((fs / "samples").glob("*.tmp"))
        grow_tmpfs(fs, "8m")  # space again: the kept rows go to disk after the others
        writer.close()
        table = read_samples(fs / "samples")
        assert table.num_rows == appended == writer.rows_written
        assert np.array_equal(table.column("time_s").to_numpy(), np.arange(appended) / 1000.0)


def test_a_dead_segment_flush_thread_is_a_failure_with_its_reason(tmp_path: Path) -> None:
    errors = Errors()
    writer = SegmentWriter(tmp_path / "samples", flush_period_s=0.05, on_error=errors)
    writer.append(row(0))
    writer.append(("not a time", 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0.0, 0.0, 0.0, 0.0))  # a row pyarrow cannot convert
    assert errors.event.wait(5.0)
    assert str(errors.items[0]).startswith("segment writer thread died: ")
    assert not list((tmp_path / "samples").glob("*.parquet"))
