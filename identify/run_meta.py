"""The checked run.json of a pzdrig run directory: the run id and each step's set points.

``read_run_meta`` raises ``DataError`` naming run.json and the field (``steps[i].voltage_v``) when the
file is missing, not JSON, or a field has the wrong type: step indices are unique whole numbers,
voltage_v is a finite number, amplitude_mm and frequency_hz are finite and > 0.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from pzdrig.identify.errors import DataError
from pzdrig.identify.tables import read_document

STEP_NUMBERS = {"voltage_v": False, "amplitude_mm": True, "frequency_hz": True}  # field -> must be > 0


@dataclass(frozen=True)
class RunMeta:
    """The run id and the step documents by step index (numeric fields checked)."""

    run_id: str
    steps: dict[int, dict]


def _finite_number(value: object) -> bool:
    """A JSON number that is finite as a float64 (not a bool, not an int beyond float range)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def _step(position: int, step: object, src: str) -> tuple[int, dict]:
    if not isinstance(step, dict):
        raise DataError(src, f"steps[{position}]", f"a step must be a JSON object, got {step!r:.60}")
    index = step.get("index")
    if isinstance(index, bool) or not isinstance(index, int):
        raise DataError(src, f"steps[{position}].index", f"must be a whole number, got {index!r:.60}")
    motion = step.get("motion")
    periodic = not isinstance(motion, dict) or motion.get("kind") in (None, "sine")
    for name, positive in STEP_NUMBERS.items():
        value = step.get(name)
        if value is None:
            continue
        if positive and not periodic and value == 0:
            step = {k: v for k, v in step.items() if k != name}  # a streamed (non-sine) step has no frequency
            continue
        if not _finite_number(value):
            raise DataError(src, f"steps[{position}].{name}", f"must be a finite number, got {value!r:.60}")
        if positive and value <= 0:
            raise DataError(src, f"steps[{position}].{name}", f"must be > 0, got {value!r}")
    commands = step.get("voltage_commands")
    if commands is not None and not isinstance(commands, list):
        raise DataError(src, f"steps[{index}].voltage_commands", f"must be a list, got {commands!r:.60}")
    return index, {k: v for k, v in step.items() if v is not None}


def read_run_meta(run_path: Path) -> RunMeta:
    """run.json of ``run_path``, checked (a run without steps has an empty ``steps``)."""
    path = run_path / "run.json"
    src = str(path)
    if not path.is_file():
        raise DataError(src, None, "run.json not found (not a pzdrig run directory)")
    try:
        doc = json.loads(read_document(path))
    except json.JSONDecodeError as exc:
        raise DataError(src, None, f"not valid JSON ({exc})") from None
    except RecursionError:
        raise DataError(src, None, "not valid JSON (nested too deeply)") from None
    if not isinstance(doc, dict):
        raise DataError(src, None, f"run.json must hold a JSON object, got {type(doc).__name__}")
    start = doc.get("start") or {}
    steps = doc.get("steps") or []
    if not isinstance(start, dict):
        raise DataError(src, "start", f"must be a JSON object, got {start!r:.60}")
    if not isinstance(steps, list):
        raise DataError(src, "steps", f"must be a list of step objects, got {steps!r:.60}")
    run_id = str(start.get("run_id") or start.get("uid") or run_path.name)
    by_index: dict[int, dict] = {}
    for position, step in enumerate(steps):
        index, meta = _step(position, step, src)
        if index in by_index:
            raise DataError(src, f"steps[{position}].index", f"step index {index} occurs twice")
        by_index[index] = meta
    return RunMeta(run_id=run_id, steps=by_index)
