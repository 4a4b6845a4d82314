"""Records of a ``dynamic-identification`` run for ``bench/identify_dynamic.py``: the run read with
identify's loader, the hold-out split, manifests for the CLI, and the step rise times.

- ``load_template_run(run_dir, work_dir)``: ``identify.dataset.load_run`` (commanded input). A run whose
  streamed steps carry ``frequency_hz: 0`` (the service writes 0 for a streamed motion; identify's run
  reader refuses a frequency <= 0) is read from a copy (segments hard-linked) whose run.json leaves those
  zeros out; the returned note says so.
- ``run_copy(run_dir, dest, keep_steps)``: a run directory with only some steps (the hold-out split for
  ``pzdrig identify`` / ``pzdrig predict``), the same run.json fix.
- ``step_rows(record, predicted)``: t63/t90 of the measured and the model force after each command
  step of a triangle record (``identify.step_times.force_step_times``).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
from pzdrig.identify.dataset import TestRecord, load_run
from pzdrig.identify.errors import DataError
from pzdrig.identify.step_times import force_step_times

SMOOTH_SAMPLES = 5
"""Centred moving average (samples) on both forces before the crossings: the measured force carries the
load cell's noise; 5 samples = 2.5 ms at 2 kHz, symmetric, so no lag."""
STROKE_FRACTION = 0.4
"""A step's response is scored up to this fraction of the time to the next command (the commands lie in
the middle of the constant-velocity phases, so the reversal is at about 0.5)."""
MIN_WINDOW_S = 0.1
"""A step is scored only with this long a constant-velocity stretch after it (t90 is about 45 ms)."""


def run_copy(run_dir: Path, dest: Path, keep_steps: set[int] | None = None) -> Path:
    """A copy of a run directory with run.json's streamed-step ``frequency_hz: 0`` left out and, with
    ``keep_steps``, only those steps (documents and samples); segments hard-linked when all are kept."""
    shutil.rmtree(dest, ignore_errors=True)
    (dest / "samples").mkdir(parents=True)
    doc = json.loads((run_dir / "run.json").read_text())
    steps = [s for s in doc.get("steps", []) if keep_steps is None or s.get("index") in keep_steps]
    for step in steps:
        if step.get("frequency_hz") == 0:
            del step["frequency_hz"]
    doc["steps"] = steps
    (dest / "run.json").write_text(json.dumps(doc))
    for seg in sorted((run_dir / "samples").glob("segment-*.parquet")):
        if keep_steps is None:
            os.link(seg, dest / "samples" / seg.name)
            continue
        table = pq.read_table(seg)
        table = table.filter(pc.is_in(table["step"], pa.array(sorted(keep_steps), table["step"].type)))
        if table.num_rows:
            pq.write_table(table, dest / "samples" / seg.name)
    return dest


def load_template_run(run_dir: Path, work_dir: Path) -> tuple[list[TestRecord], str]:
    """(records, note): one record per step, input = the commanded voltage per sample."""
    try:
        return load_run(run_dir, input_source="commanded").tests, ""
    except DataError as exc:
        if "frequency_hz" not in str(exc.column or ""):
            raise
        note = (f"identify's run reader refused the run ({exc}); read from a copy whose run.json leaves out "
                f"the streamed steps' frequency_hz = 0")
    return load_run(run_copy(run_dir, work_dir / run_dir.name), input_source="commanded").tests, note


def step_of(record: TestRecord) -> int:
    return int(record.provenance["step"])


def motion(record: TestRecord) -> dict:
    return record.provenance.get("motion") or {}


def split_holdout(records: list[TestRecord], holdout_seed: int) -> tuple[list[TestRecord], TestRecord]:
    """The template's hold-out record: the random step whose motion seed is ``holdout_seed`` (the last)."""
    held = [r for r in records if motion(r).get("kind") == "random" and motion(r).get("seed") == holdout_seed]
    if len(held) != 1:
        raise RuntimeError(f"expected one random record with seed {holdout_seed}, found {len(held)} "
                           f"({[motion(r) for r in records]})")
    return [r for r in records if r is not held[0]], held[0]


def _smooth(f: np.ndarray) -> np.ndarray:
    k = np.ones(SMOOTH_SAMPLES) / SMOOTH_SAMPLES
    out = np.convolve(f, k, mode="same")
    h = SMOOTH_SAMPLES // 2
    out[:h], out[-h:] = f[:h], f[-h:]
    return out


def step_rows(record: TestRecord, predicted: np.ndarray) -> list[dict]:
    """t63/t90 (ms) after each change of the commanded input, measured vs model. The step time is the
    sample before the command column changes (the command is in force over the interval ending at the
    sample where it appears), the same for both forces."""
    t, u = record.time_s, record.input_u
    ks = np.flatnonzero(np.diff(u) != 0) + 1
    meas, pred = _smooth(np.asarray(record.force_n, float)), _smooth(np.asarray(predicted, float))
    rows = []
    for i, k in enumerate(ks):
        t_step = float(t[k - 1])
        gap = (t[ks[i + 1]] - t_step) if i + 1 < len(ks) else (t_step - t[ks[i - 1]] if i else t[-1] - t_step)
        end = min(t_step + STROKE_FRACTION * gap, float(t[-1]))
        v_s = np.convolve(record.velocity_m_s, np.ones(21) / 21, mode="same")
        v0 = float(np.median(v_s[(t >= t_step) & (t < t_step + 0.01)]))
        slow = np.flatnonzero((t > t_step) & (np.abs(v_s) < 0.8 * abs(v0)))
        if len(slow):
            end = min(end, float(t[slow[0]]))
        if end - t_step < MIN_WINDOW_S:
            continue
        try:
            a = force_step_times(t, meas, t_step, end)
            b = force_step_times(t, pred, t_step, end)
        except ValueError:
            continue
        v = float(np.median(record.velocity_m_s[(t >= t_step) & (t < end)]))
        rows.append({"record": record.name, "step": f"{u[k - 1]:g}->{u[k]:g} V", "velocity_m_s": v,
                     "sim_t63_ms": 1e3 * a["t63_s"], "model_t63_ms": 1e3 * b["t63_s"],
                     "sim_t90_ms": 1e3 * a["t90_s"], "model_t90_ms": 1e3 * b["t90_s"],
                     "sim_force_change_n": a["force_after_n"] - a["force_before_n"],
                     "model_force_change_n": b["force_after_n"] - b["force_before_n"]})
    return rows
