"""Record kinds (sine / steps / random), step-record metrics (t63, t90) and the per-sample input of a
run with the monitor columns (measured stack voltage, commanded setpoint)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from id_random import band_limited
from id_synth import SCALES, sine
from pzdrig.identify.dataset import TestRecord, load_run
from pzdrig.identify.errors import DataError
from pzdrig.identify.metrics import metrics_for_test
from pzdrig.identify.models import DamperModel
from pzdrig.identify.prepare_records import prepare_record
from pzdrig.identify.record_kind import detect_kind

LAG_S = 0.02


def _viscous() -> DamperModel:
    model = DamperModel.create("viscous", SCALES, [0.0, 1.0], dependence={"c": "linear"}, input_lag_s=LAG_S)
    model.values = {"c[u=0]": 2000.0, "c[u=1]": 9000.0, "f0": 0.0}
    return model


def _record(t, x, v, f, u, **kw) -> TestRecord:
    return TestRecord(name="r", time_s=t, displacement_m=x, velocity_m_s=v, force_n=f, input_u=u, **kw)


def _steps_at_constant_velocity(rate_hz: float = 1000.0):
    """2 s at 10 mm/s (x from -10 to +10 mm), the input stepping 0 <-> 1 every 0.25 s."""
    t = np.arange(int(2.0 * rate_hz)) / rate_hz
    v = np.full_like(t, 0.01)
    x = -0.01 + 0.01 * t
    u = (np.floor(t / 0.25) % 2).astype(float)
    return t, x, v, u


def test_kinds_from_the_data_and_from_the_step_document() -> None:
    rng = np.random.default_rng(0)
    t, x, v = sine(0.01, 1.0, cycles=5.0)
    assert detect_kind(t, x, np.zeros_like(t), 1.0, input_varies=False) == "sine"
    ts, xs, _vs, us = _steps_at_constant_velocity()
    assert detect_kind(ts, xs, us, 0.25, input_varies=True) == "steps"
    xr, _ = band_limited(rng, len(ts), 1000.0, (0.2, 5.0), 0.005)
    ur, _ = band_limited(rng, len(ts), 1000.0, (0.0, 20.0), 0.5)
    assert detect_kind(ts, xr, 1.0 + ur, 1.0, input_varies=True) == "random"
    assert detect_kind(ts, xr, np.ones_like(ts), 1.0, input_varies=False) == "random"
    telegraph = (rng.random(len(ts) // 2) > 0.5).repeat(2).astype(float)  # 2 ms dwell: random, not steps
    assert detect_kind(ts, xs, telegraph, 1.0, input_varies=True) == "random"
    # the step document's kinds win over the data
    assert detect_kind(t, x, np.zeros_like(t), 1.0, False, {"motion": {"kind": "random"}}) == "random"
    assert detect_kind(ts, xr, 1.0 + ur, 1.0, True, {"motion": {"kind": "triangle"}, "input": {"kind": "steps"}}) == "steps"


def test_step_record_t63_and_t90_of_a_first_order_lag() -> None:
    """Viscous force at constant velocity follows the lagged input: t63 = tau, t90 = tau ln 10."""
    model = _viscous()
    t, x, v, u = _steps_at_constant_velocity()
    force = model.simulate(t, x, v, u)
    test = prepare_record(_record(t, x, v, force, u), input_span=1.0)
    assert test.kind == "steps" and test.input_varies
    exact = metrics_for_test(test, force)
    assert exact["steps_scored"] == 6  # the steps after the 0.5 s run-in
    assert exact["t63_measured_ms"] == pytest.approx(1e3 * LAG_S, abs=1.5)
    assert exact["t90_measured_ms"] == pytest.approx(1e3 * LAG_S * np.log(10), abs=1.5)
    assert exact["t63_error_ms"] == 0.0 and exact["nrmse_std"] == 0.0
    slower = DamperModel.create("viscous", SCALES, [0.0, 1.0], dependence={"c": "linear"}, input_lag_s=2 * LAG_S)
    slower.values = dict(model.values)
    late = metrics_for_test(test, slower.simulate(t, x, v, u))
    assert late["t63_predicted_ms"] == pytest.approx(2e3 * LAG_S, abs=2.0)
    assert late["t63_error_ms"] == pytest.approx(1e3 * LAG_S, abs=2.0)


def _monitor_run(tmp_path: Path, measured: np.ndarray, commanded: np.ndarray) -> Path:
    t, x, v, u = _steps_at_constant_velocity()
    force = _viscous().simulate(t, x, v, commanded)
    run = tmp_path / "run-m"
    (run / "samples").mkdir(parents=True)
    pd.DataFrame({"time_s": 100.0 + t, "displacement_m": x, "velocity_m_s": v, "force_n": force,
                  "voltage_v": np.round(commanded, 0), "stack_voltage_v": measured, "voltage_command_v": commanded,
                  "stack_current_a": np.zeros_like(t), "displacement_setpoint_m": x,
                  "step": np.zeros(len(t), dtype=np.int64)}).to_parquet(run / "samples" / "segment-00000.parquet")
    # a streamed step's document: no sine, so frequency_hz and amplitude_mm are written as 0 (none)
    doc = {"start": {"uid": "run-m"}, "steps": [{"index": 0, "voltage_v": 0.0, "frequency_hz": 0.0, "amplitude_mm": 0.0,
                                                 "motion": {"kind": "triangle"}, "input": {"kind": "steps"}}]}
    (run / "run.json").write_text(json.dumps(doc))
    return run


def test_run_input_measured_by_default_commanded_on_request(tmp_path: Path) -> None:
    t, _x, _v, u = _steps_at_constant_velocity()
    measured = 0.98 * u + 0.01
    measured[100:110] = np.nan  # monitor frames missing: interpolated
    run = _monitor_run(tmp_path, measured, u)
    (record,) = load_run(run).tests
    assert record.provenance["input_source"] == "measured" and np.all(np.isfinite(record.input_u))
    np.testing.assert_allclose(record.input_u[:100], measured[:100])
    assert record.provenance["input"] == {"kind": "steps"}
    assert record.frequency_hz is None and record.amplitude_m is None
    (commanded,) = load_run(run, "commanded").tests
    np.testing.assert_array_equal(commanded.input_u, u)
    both = load_run(run, "both").tests
    assert [r.name for r in both] == ["run-m/step000/measured", "run-m/step000/commanded"]


def test_run_without_the_monitor_falls_back_and_names_what_is_missing(tmp_path: Path) -> None:
    t, _x, _v, u = _steps_at_constant_velocity()
    run = _monitor_run(tmp_path, np.full_like(t, np.nan), u)  # monitor off: every value NaN
    (record,) = load_run(run).tests
    assert record.provenance["input_source"] == "commanded"
    with pytest.raises(DataError, match="measured input was asked for") as info:
        load_run(run, "measured")
    assert info.value.column == "stack_voltage_v"



def test_an_older_runs_constant_step_fits_on_its_setpoint_when_the_commanded_input_is_asked(tmp_path: Path) -> None:
    """A run from before the monitor columns: a constant-voltage sine step has neither voltage_command_v
    nor voltage_commands; its command was the step's voltage_v throughout (the default keeps voltage_v,
    the amplifier poll)."""
    t = np.arange(0.0, 2.0, 1e-3)
    x = 0.01 * np.sin(2 * np.pi * t)
    run = tmp_path / "run-old"
    (run / "samples").mkdir(parents=True)
    pd.DataFrame({"time_s": t, "displacement_m": x, "velocity_m_s": 0.02 * np.pi * np.cos(2 * np.pi * t),
                  "force_n": 500.0 * np.cos(2 * np.pi * t), "voltage_v": np.full_like(t, 60.1),
                  "step": np.zeros(len(t), dtype=np.int64)}).to_parquet(run / "samples" / "segment-00000.parquet")
    doc = {"start": {"uid": "run-old"}, "steps": [{"index": 0, "voltage_v": 60.0, "frequency_hz": 1.0,
                                                   "amplitude_mm": 10.0}]}
    (run / "run.json").write_text(json.dumps(doc))
    (default,) = load_run(run).tests
    assert default.provenance["input_source"] == "voltage_v" and np.all(default.input_u == 60.1)
    (commanded,) = load_run(run, "commanded").tests
    assert commanded.provenance["input_source"] == "step voltage_v" and np.all(commanded.input_u == 60.0)
    with pytest.raises(DataError, match="measured input was asked for"):
        load_run(run, "measured")

def test_inputs_beyond_the_levels_make_the_default_dependence_clamped() -> None:
    """Constant sines at 0 and 150 V give linear laws by default; a random record down to -20 V would
    extrapolate them (a damping can turn negative): piecewise, clamped outside, instead."""
    from pzdrig.identify.fitting import clamped_dependence

    t, x, v = sine(0.01, 1.0, cycles=5.0)
    tests = [prepare_record(_record(t, x, v, 1000.0 * v, np.full_like(t, u), nominal_input=u, frequency_hz=1.0),
                            input_span=150.0) for u in (0.0, 150.0)]
    assert clamped_dependence("spencer", [0.0, 150.0], tests) is None
    noisy = tests[0]
    noisy.input_u = noisy.input_u + 1.0  # sensor noise-sized excursions (< 2 % of the span) do not count
    assert clamped_dependence("spencer", [0.0, 150.0], tests) is None
    noisy.input_u = noisy.input_u - 21.0
    dep = clamped_dependence("spencer", [0.0, 150.0], tests)
    assert dep == {"alpha": "piecewise", "c0": "piecewise", "c1": "piecewise", "f0": "piecewise"}
