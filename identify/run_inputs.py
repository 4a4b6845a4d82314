"""Which per-sample input a record of a pzdrig run is fitted on.

A run's segments may carry the measured stack voltage ``stack_voltage_v`` (SAMPLE_MONITOR, on the
sample clock; NaN where the monitor was off or its frame missing) and the commanded amplifier setpoint
``voltage_command_v``; older runs carry only ``voltage_v`` (the amplifier poll, coarse in time) and,
for a step that switched the voltage, its ``voltage_commands`` in the step document.

``INPUT_SOURCES``: ``measured`` (stack_voltage_v), ``commanded`` (voltage_command_v, else the step
document's voltage_commands), ``both`` (one record per available input). Default (None): measured
when the step has it, else commanded, else ``voltage_v``. A monitor column counts for a step when at
least ``MIN_FINITE_FRACTION`` of its samples are finite; the gaps are filled by linear interpolation.

Where a step has both, the commanded input is re-timed on the measured one (``identify.command_timing``:
each change moved to where stack_voltage_v starts to respond; the host's timing of the command is
jittered by a few ms) unless ``retime=False``; its provenance then says so, with the shifts.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from pzdrig.identify.command_timing import retime_command
from pzdrig.identify.errors import DataError

INPUT_SOURCES = ("measured", "commanded", "both")
MONITOR_COLUMNS = ("stack_voltage_v", "stack_current_a", "voltage_command_v", "displacement_setpoint_m")
MIN_FINITE_FRACTION = 0.95
RETIMED_SOURCE = "commanded, re-timed on stack_voltage_v"


def filled(values: np.ndarray, time_s: np.ndarray) -> np.ndarray | None:
    """``values`` with NaN gaps interpolated, or None when fewer than MIN_FINITE_FRACTION are finite."""
    ok = np.isfinite(values)
    if ok.mean() < MIN_FINITE_FRACTION or ok.sum() < 2:
        return None
    if ok.all():
        return values
    return np.interp(time_s, time_s[ok], values[ok])


def step_inputs(group: pd.DataFrame, time_s: np.ndarray, commanded_doc: np.ndarray | None, source: str | None,
                where: str, retime: bool = True) -> list[tuple[str, np.ndarray, dict]]:
    """[(input source label, input per sample, provenance extras)] for one step (``source`` as in
    INPUT_SOURCES or None); ``commanded_doc``: the step document's voltage_commands per sample, if any;
    ``retime``: re-time a commanded input on the measured one where both are present (the extras then
    hold ``input_source`` = RETIMED_SOURCE and ``command_timing``, ``Retimed.summary``)."""
    return [(label, values, _retimed(label, values, time_s, group, retime))
            for label, values in _choose(group, time_s, commanded_doc, source, where)]


def _retimed(label: str, values: np.ndarray, time_s: np.ndarray, group: pd.DataFrame, retime: bool) -> dict:
    """Re-time ``values`` in place when it is the commanded input and the measured one is present."""
    if not retime or label != "commanded" or "stack_voltage_v" not in group:
        return {}
    measured = filled(group["stack_voltage_v"].to_numpy(float), time_s)
    if measured is None:
        return {}
    result = retime_command(time_s, values, measured)
    if not result.shifts_s and not result.skipped:  # no change of the command
        return {}
    values[:] = result.command_v
    return {"input_source": RETIMED_SOURCE, "command_timing": result.summary()}


def _choose(group: pd.DataFrame, time_s: np.ndarray, commanded_doc: np.ndarray | None, source: str | None,
            where: str) -> list[tuple[str, np.ndarray]]:
    if source is not None and source not in INPUT_SOURCES:
        raise ValueError(f"input source '{source}' is not one of {INPUT_SOURCES}")
    measured = filled(group["stack_voltage_v"].to_numpy(float), time_s) if "stack_voltage_v" in group else None
    commanded = (filled(group["voltage_command_v"].to_numpy(float), time_s) if "voltage_command_v" in group
                 else None)
    if commanded is None:
        commanded = None if commanded_doc is None else np.array(commanded_doc, float)
    else:
        commanded = np.array(commanded, float)
    found = {"measured": measured, "commanded": commanded}
    if source in ("measured", "commanded"):
        if found[source] is None:
            column = "stack_voltage_v" if source == "measured" else "voltage_command_v"
            raise DataError(where, column, f"the {source} input was asked for, but the step has no {column} "
                                           f"(or fewer than {MIN_FINITE_FRACTION:.0%} finite samples)")
        return [(source, found[source])]
    if source == "both":
        both = [(k, v) for k, v in found.items() if v is not None]
        if both:
            return both
    for key in ("measured", "commanded"):
        if found[key] is not None:
            return [(key, found[key])]
    if "voltage_v" in group:
        return [("voltage_v", group["voltage_v"].to_numpy(float))]
    return []
