"""Append-only Parquet sample segments: ``samples/segment-NNNNN.parquet``.

Rows are buffered in memory and written as a new segment file at least every ``flush_period_s``
(<= 1 s), so a crash loses at most that much. Each file is written under a temporary name, fsync'd,
renamed into place and its directory fsync'd (``durable.replace_durably``): a segment on disk is
always complete and readable, after a kill -9 or a power cut too. A failed write (disk full, EIO ...)
removes the partial file, keeps its rows buffered (the next flush, e.g. ``close``, tries them again,
so the segments on disk never have a hole), is raised as ``StoreWriteError`` and handed to
``on_error``; the flush thread then stops (a dead flush thread is never silent: any exception there
goes to ``on_error``).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from pzdrig.service.storage.durable import StoreWriteError, remove_quietly, replace_durably

log = logging.getLogger(__name__)

SAMPLE_COLUMNS = ("time_s", "sample_counter", "displacement_m", "velocity_m_s", "force_n", "voltage_v",
                  "damper_temperature_c", "step", "stack_voltage_v", "stack_current_a", "displacement_setpoint_m",
                  "voltage_command_v")
"""Segment columns in row order. The last four (SAMPLE_MONITOR and the step's command list) came
with issue 12: a segment written before reads them as nulls."""

SAMPLE_SCHEMA = pa.schema([
    ("time_s", pa.float64()),
    ("sample_counter", pa.uint16()),
    ("displacement_m", pa.float64()),
    ("velocity_m_s", pa.float64()),
    ("force_n", pa.float64()),
    ("voltage_v", pa.float64()),
    ("damper_temperature_c", pa.float64()),
    ("step", pa.int32()),
    ("stack_voltage_v", pa.float64()),
    ("stack_current_a", pa.float64()),
    ("displacement_setpoint_m", pa.float64()),
    ("voltage_command_v", pa.float64()),
])

SEGMENT_GLOB = "segment-*.parquet"


class SegmentWriter:
    """Thread-safe buffered writer; ``append`` is cheap enough for the CAN reader thread at 5 kHz."""

    def __init__(self, samples_dir: Path, flush_period_s: float = 0.5,
                 on_error: Callable[[BaseException], None] | None = None) -> None:
        if not 0.0 < flush_period_s <= 1.0:
            raise ValueError(f"flush_period_s={flush_period_s} must be in (0, 1] s")
        self.samples_dir = samples_dir
        self.on_error = on_error
        self.error: BaseException | None = None  # the first failed write, if any
        self.samples_dir.mkdir(parents=True, exist_ok=True)
        self.flush_period_s = flush_period_s
        self._lock = threading.Lock()
        self._flush_lock = threading.Lock()  # one flush at a time: segments stay in row order
        self._rows: list[tuple] = []
        self._next_index = len(list(samples_dir.glob(SEGMENT_GLOB)))
        self.rows_written = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._flush_loop, name="segment-flush", daemon=True)
        self._thread.start()

    def append(self, row: tuple) -> None:
        """Append one row in ``SAMPLE_COLUMNS`` order."""
        with self._lock:
            self._rows.append(row)

    @property
    def rows_pending(self) -> int:
        """Rows appended but not (yet) on disk."""
        return len(self._rows)

    def flush(self) -> Path | None:
        """Write buffered rows as one new segment; return its path (None if nothing buffered)."""
        with self._flush_lock:
            return self._flush()

    def _flush(self) -> Path | None:
        with self._lock:
            rows, self._rows = self._rows, []
            if not rows:
                return None
            index = self._next_index
            self._next_index += 1
        columns = list(zip(*rows, strict=True))
        arrays = [pa.array(np.asarray(values), type=field.type) for values, field in zip(columns, SAMPLE_SCHEMA,
                                                                                          strict=True)]
        table = pa.Table.from_arrays(arrays, schema=SAMPLE_SCHEMA)
        path = self.samples_dir / f"segment-{index:05d}.parquet"
        tmp = path.with_suffix(".parquet.tmp")
        try:
            pq.write_table(table, tmp)
            replace_durably(tmp, path)
        except OSError as exc:
            remove_quietly(tmp)
            with self._lock:
                self._rows[:0] = rows  # kept for the next try
            error = StoreWriteError("segment", path, exc)
            self._report(error)
            raise error from exc
        self.rows_written += len(rows)
        return path

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.flush()

    def _report(self, error: BaseException) -> None:
        if self.error is None:
            self.error = error
        if self.on_error is not None:
            self.on_error(error)

    def _flush_loop(self) -> None:
        try:
            while not self._stop.wait(self.flush_period_s):
                self.flush()
        except StoreWriteError as exc:
            log.error("segment writer of %s stopped: %s", self.samples_dir, exc)
        except Exception as exc:  # noqa: BLE001 - a dead flush thread is a failure with its reason
            log.exception("segment writer of %s died", self.samples_dir)
            self._report(RuntimeError(f"segment writer thread died: {type(exc).__name__}: {exc}"))


def segment_paths(samples_dir: Path) -> list[Path]:
    return sorted(samples_dir.glob(SEGMENT_GLOB))


def read_samples(samples_dir: Path) -> pa.Table:
    """All complete segments of a run, in order (an empty table if none)."""
    paths = segment_paths(samples_dir)
    if not paths:
        return SAMPLE_SCHEMA.empty_table()
    return pa.concat_tables([pq.read_table(path, schema=SAMPLE_SCHEMA) for path in paths])
