"""The input lag, identified with the other parameters from a test whose input switches while the damper
moves (known truth)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from id_synth import SCALES, force_noise, sine, synthetic_tests, write_run
from pzdrig.identify.jobs import run_identification
from pzdrig.identify.models import DamperModel

TRUE_LAG_S = 0.02
RATE_HZ = 400.0


def _model(name: str = "viscous", rate_limit_per_s: float = 0.0) -> DamperModel:
    if name == "viscous":
        model = DamperModel.create("viscous", SCALES, [0.0, 1.0], dependence={"c": "linear"},
                                   input_lag_s=TRUE_LAG_S, input_rate_limit_per_s=rate_limit_per_s)
        model.values = {"c[u=0]": 2000.0, "c[u=1]": 9000.0, "f0": 5.0}
        return model
    model = DamperModel.create("bingham", SCALES, [0.0, 1.0], dependence={"fc": "linear", "c0": "linear"},
                               input_lag_s=TRUE_LAG_S)
    model.values = {"fc[u=0]": 50.0, "fc[u=1]": 400.0, "c0[u=0]": 1000.0, "c0[u=1]": 3000.0, "f0": 5.0}
    return model


def _switching_test(model: DamperModel, seed: int, half_period_s: float = 0.35):
    """1 Hz, 10 mm sine for 6 cycles; the input square-waves 0 <-> 1 every ``half_period_s`` (not a
    multiple of the drive period, so the switches fall at every phase). 1 % white force noise."""
    t, x, v = sine(0.01, 1.0, cycles=6.0, points_per_cycle=int(RATE_HZ))
    u = (np.floor(t / half_period_s) % 2).astype(float)
    f = model.simulate(t, x, v, u)
    f = f + force_noise(np.random.default_rng(seed), len(t), 0.01 * np.max(np.abs(f)), RATE_HZ)
    return ("switching", t, x, v, f, u, 0.01, 1.0)


def _run(tmp_path: Path, model: DamperModel, with_switching: bool, seed: int = 3) -> Path:
    conditions = [(u, 0.01, f) for u in (0.0, 1.0) for f in (0.5, 1.5)]
    tests = synthetic_tests(model, conditions, noise_frac=0.01, seed=seed, cycles=4.0, points_per_cycle=400)
    if with_switching:
        tests.append(_switching_test(model, seed + 100))
    return write_run(tmp_path, tests)


@pytest.mark.parametrize("name", ["viscous", "bingham"])
def test_lag_identified_from_a_switching_test_within_its_interval(tmp_path: Path, name: str) -> None:
    run_dir = _run(tmp_path, _model(name), with_switching=True)
    result = run_identification([run_dir], name, make_plots=False)
    lag = result.fit.input_lag
    assert lag is not None and len(lag.tests) == 1
    assert lag.ci95_s[0] <= TRUE_LAG_S <= lag.ci95_s[1], lag
    assert lag.tau_s == pytest.approx(TRUE_LAG_S, rel=0.03)
    assert 0 < lag.stderr_s < 0.2 * TRUE_LAG_S
    assert lag.cost < 0.5 * lag.cost_without_lag  # the lag explains most of the switching test's error
    assert result.fit.model.input_lag_s == lag.tau_s
    export = result.controller_export
    assert export["input_lag_identified"] is True and export["input_lag_s"] == lag.tau_s
    assert export["input_lag_fit"]["ci95_s"] == list(lag.ci95_s)
    # the varying-input test is in the joint fit (the lag is fitted with the rest) and in the metrics as
    # a step record (t63 / t90 after its switches), but not in the per-level c_eq table
    varying = [t.name for t in result.tests if t.input_varies]
    assert len(varying) == 1 and varying[0] in result.fit.tests
    assert [t.kind for t in result.tests if t.input_varies] == ["steps"]
    assert varying[0] not in [row["test"] for row in export["c_eq_table"]]
    row = next(r for r in result.per_test if r["test"] == varying[0])
    assert row["kind"] == "steps" and row["steps_scored"] >= 10
    assert row["t63_error_ms"] < 0.2 * row["t63_measured_ms"]
    assert any(e.name == "input_lag_s" for e in result.fit.estimates)
    assert "input lag tau = " in result.report_text and "identified from 1 varying-input test" in result.report_text
    json.dumps(export)  # JSON-able


def test_constant_inputs_do_not_identify_the_lag_and_a_given_lag_is_kept(tmp_path: Path) -> None:
    run_dir = _run(tmp_path / "constant", _model(), with_switching=False)
    result = run_identification([run_dir], "viscous", make_plots=False)
    assert result.fit.input_lag is None and result.controller_export["input_lag_identified"] is False
    assert result.fit.model.input_lag_s == 0.0
    assert "not identified" in result.report_text
    given = run_identification([_run(tmp_path / "given", _model(), with_switching=True)], "viscous",
                               make_plots=False, input_lag_s=0.005)
    assert given.fit.input_lag is None and given.fit.model.input_lag_s == 0.005


def test_a_switching_test_alone_identifies_the_model_and_its_lag(tmp_path: Path) -> None:
    """No constant-input test: the levels are knots spread over the observed input range (0..1), and the
    lag and the input dependence come from the switching test alone."""
    truth = _model()
    run_dir = write_run(tmp_path, [_switching_test(truth, 1)])
    result = run_identification([run_dir], "viscous", make_plots=False)
    model = result.fit.model
    assert model.levels[0] == 0.0 and model.levels[-1] == 1.0 and len(model.levels) == 5
    assert result.fit.input_lag is not None
    assert result.fit.input_lag.tau_s == pytest.approx(TRUE_LAG_S, rel=0.05)
    for u in (0.0, 1.0):
        assert model.base_value("c", u) == pytest.approx(truth.base_value("c", u), rel=0.03)


def test_rate_limit_identified_with_the_lag(tmp_path: Path) -> None:
    """A switching input whose effective value slews at 5 /s after a 20 ms lag (the amplifier's slew): the
    joint fit finds both (the grid scan starts the rate limit; least squares alone would not see it)."""
    truth = _model(rate_limit_per_s=5.0)
    run_dir = _run(tmp_path, truth, with_switching=True)
    result = run_identification([run_dir], "viscous", make_plots=False)
    model = result.fit.model
    assert model.input_rate_limit_per_s == pytest.approx(5.0, rel=0.05)
    assert model.input_lag_s == pytest.approx(TRUE_LAG_S, rel=0.1)
    assert result.controller_export["model"]["coeffs"] == model.coeffs().tolist()
    assert "input rate limit = " in result.report_text


def test_lag_from_an_external_file_with_an_input_column(tmp_path: Path) -> None:
    """An engineer's own files: text columns time, displacement (mm), velocity (mm/s), force (N) and the
    measured current (mA) per sample, described by a manifest; the CLI reports and exports the lag."""
    import subprocess
    import sys

    model = _model("bingham")
    tests = synthetic_tests(model, [(u, 0.01, f) for u in (0.0, 1.0) for f in (0.5, 1.5)], seed=8, cycles=4.0)
    tests.append(_switching_test(model, 9))
    lines = ['name = "own rig"', "[input]", 'name = "current"', 'unit = "A"', "[format]", 'kind = "text"',
             'columns = ["time", "displacement", "velocity", "force", "input"]',
             'units = { time = "s", displacement = "mm", velocity = "mm/s", force = "N", input = "mA" }']
    for name, t, x, v, f, u, _amplitude, freq in tests:
        np.savetxt(tmp_path / f"{name}.txt", np.column_stack([t, x * 1e3, v * 1e3, f, u * 1e3]))
        lines += ["[[tests]]", f'file = "{name}.txt"', f"input = {float(u[0])!r}", f"frequency_hz = {freq!r}"]
    (tmp_path / "manifest.toml").write_text("\n".join(lines) + "\n")
    out = tmp_path / "model.json"
    done = subprocess.run([sys.executable, "-m", "pzdrig.cli", "identify", str(tmp_path / "manifest.toml"),
                           "--model", "bingham", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "identified from 1 varying-input test" in done.stdout
    export = json.loads(out.read_text())
    assert export["input_lag_identified"] is True
    lo, hi = export["input_lag_fit"]["ci95_s"]
    assert lo <= TRUE_LAG_S <= hi and export["input_lag_fit"]["tests"] == ["switching"]


def test_lag_from_a_run_reads_the_commanded_voltage_not_the_polled_one(tmp_path: Path) -> None:
    """A pzdrig run whose step switched the voltage during the motion: run.json's voltage_commands give
    the input; the per-sample voltage_v (the amplifier poll, here every 50 ms) would not time it."""
    from pzdrig.identify.dataset import load_run
    from pzdrig.identify.errors import DataError

    model = _model()
    tests = synthetic_tests(model, [(u, 0.01, f) for u in (0.0, 1.0) for f in (0.5, 1.5)], seed=11, cycles=4.0)
    name, t, x, v, f, u, amp, freq = _switching_test(model, 12)
    polled = u[np.minimum((np.floor(t / 0.05) * 0.05 * RATE_HZ).astype(int), len(u) - 1)]  # sample-and-hold
    polled = np.concatenate([np.zeros(20), polled[:-20]])  # ... and 50 ms late
    run_dir = write_run(tmp_path, [*tests, (name, t, x, v, f, polled, amp, freq)])
    doc = json.loads((run_dir / "run.json").read_text())
    offset = doc["steps"][4]["start_time"]  # write_run's rig clock of that step
    switches = np.flatnonzero(np.diff(u)) + 1
    doc["steps"][4]["voltage_commands"] = [{"time_s": offset + float(t[0]), "voltage_v": float(u[0])}] + [
        {"time_s": offset + float(t[i]) - 0.5 / RATE_HZ, "voltage_v": float(u[i])} for i in switches]
    (run_dir / "run.json").write_text(json.dumps(doc))
    record = load_run(run_dir).tests[4]
    np.testing.assert_array_equal(record.input_u, u)
    assert record.provenance["input_source"] == "voltage_commands"
    lag = run_identification([run_dir], "viscous", make_plots=False).fit.input_lag
    assert lag.ci95_s[0] <= TRUE_LAG_S <= lag.ci95_s[1]
    doc["steps"][4]["voltage_commands"][2]["time_s"] = 0.0
    (run_dir / "run.json").write_text(json.dumps(doc))
    with pytest.raises(DataError, match=r"steps\[4\].voltage_commands.*time_s decreases at entry 2"):
        load_run(run_dir)
