"""Records of a ``dynamic-identification`` run for ``bench/identify_dynamic.py``: the run read with
identify's loader, the hold-out split, manifests for the CLI, and the step rise times.

- ``load_template_run(run_dir, work_dir)``: ``identify.dataset.load_run`` (commanded input). A run whose
  streamed steps carry ``frequency_hz: 0`` (the service writes 0 for a streamed motion; identify's run
  reader refuses a frequency <= 0) is read from a copy (segments hard-linked) whose run.json leaves those
  zeros out; the returned note says so.
- ``write_manifest(directory, records)``: CSV (time s, displacement mm, velocity mm/s, force N, input V)
  + manifest with an input column, for ``pzdrig identify`` / ``pzdrig predict``.
- ``step_rows(record, predicted)``: t63/t90 of the measured and the model force after each command
  step of a triangle record (``identify.step_times.force_step_times``).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
from pzdrig.identify.dataset import TestRecord, load_run
from pzdrig.identify.errors import DataError
from pzdrig.identify.step_times import force_step_times

SMOOTH_SAMPLES = 5
"""Centred moving average (samples) on both forces before the crossings: the measured force carries the
load cell's noise; 5 samples = 2.5 ms at 2 kHz, symmetric, so no lag."""
STROKE_FRACTION = 0.4
"""A step's response is scored up to this fraction of the time to the next command (the commands lie in
the middle of the constant-velocity phases, so the reversal is at about 0.5)."""


def load_template_run(run_dir: Path, work_dir: Path) -> tuple[list[TestRecord], str]:
    """(records, note): one record per step, input = the commanded voltage per sample."""
    try:
        return load_run(run_dir, input_source="commanded").tests, ""
    except DataError as exc:
        if "frequency_hz" not in str(exc.column or ""):
            raise
        note = (f"identify's run reader refused the run ({exc}); read from a copy whose run.json leaves out "
                f"the streamed steps' frequency_hz = 0")
    copy = work_dir / run_dir.name
    shutil.rmtree(copy, ignore_errors=True)
    shutil.copytree(run_dir, copy, copy_function=os.link)
    doc = json.loads((run_dir / "run.json").read_text())
    for step in doc.get("steps", []):
        if step.get("frequency_hz") == 0:
            del step["frequency_hz"]
    (copy / "run.json").unlink()
    (copy / "run.json").write_text(json.dumps(doc))
    return load_run(copy, input_source="commanded").tests, note


def motion(record: TestRecord) -> dict:
    return record.provenance.get("motion") or {}


def split_holdout(records: list[TestRecord], holdout_seed: int) -> tuple[list[TestRecord], TestRecord]:
    """The template's hold-out record: the random step whose motion seed is ``holdout_seed`` (the last)."""
    held = [r for r in records if motion(r).get("kind") == "random" and motion(r).get("seed") == holdout_seed]
    if len(held) != 1:
        raise RuntimeError(f"expected one random record with seed {holdout_seed}, found {len(held)} "
                           f"({[motion(r) for r in records]})")
    return [r for r in records if r is not held[0]], held[0]


def write_manifest(directory: Path, records: list[TestRecord]) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    lines = ['name = "dynamic-identification"', "", "[input]", 'name = "voltage"', 'unit = "V"', "", "[format]",
             'kind = "csv"', 'columns = ["time", "displacement", "velocity", "force", "input"]',
             'units = { time = "s", displacement = "mm", velocity = "mm/s", force = "N", input = "V" }', ""]
    for r in records:
        name = r.name.replace("/", "-")
        pd.DataFrame({"time": r.time_s, "displacement": r.displacement_m * 1e3, "velocity": r.velocity_m_s * 1e3,
                      "force": r.force_n, "input": r.input_u}).to_csv(directory / f"{name}.csv", index=False,
                                                                       float_format="%.9g")
        lines += ["[[tests]]", f'file = "{name}.csv"', ""]
    manifest = directory / "manifest.toml"
    manifest.write_text("\n".join(lines))
    return manifest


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
