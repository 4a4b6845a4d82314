"""Part 3 of bench/identify.py: identification of the simulated-rig sample_logs against the simulator's
truth: c_eq(U) of the identified model against ``equivalent_damping_true``, and the input lag identified
from a voltage-switching run against the lag the simulator's own chain implies.

Imported by bench/identify.py after it has put the project root first on sys.path.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from identify_common import KEY, SAMPLE_LOGS
from pzdrig.identify.dataset import load_sources
from pzdrig.identify.fitting import fit
from pzdrig.identify.jobs import prepare_dataset
from pzdrig.identify.validation import evaluate


def sample_logs() -> dict:
    runs = sorted(p.parent for p in SAMPLE_LOGS.glob("*/run.json"))
    if not runs:
        print(f"== sample_logs: none in {SAMPLE_LOGS}: skipped")
        return {"skipped": "no sample_logs runs"}
    try:
        from pzdrig.rig.sim.damper import equivalent_damping_true
    except ImportError as exc:
        print(f"== sample_logs: rig.sim.damper not importable ({exc}): skipped")
        return {"skipped": "rig.sim.damper absent"}
    from pzdrig.identify.export import model_c_eq

    out = {}
    lag_runs = [r for r in runs if any(s.get("voltage_commands") for s in json.loads((r / "run.json").read_text())
                                       .get("steps", []))]
    runs = [r for r in runs if r not in lag_runs]
    for run in lag_runs:
        out[run.name] = input_lag_against_truth(run, runs)
    for run in runs:
        data = load_sources([run])
        tests = prepare_dataset(data)
        print(f"== sample_logs/{run.name}: {len(tests)} steps")
        for name in ("viscous", "spencer"):
            t0 = time.perf_counter()
            result = fit(name, tests, seed=0)
            elapsed = time.perf_counter() - t0
            errs = []
            for t, rec in zip(tests, data.tests, strict=True):
                temp = float(np.mean(rec.damper_temperature_c)) if rec.damper_temperature_c is not None else 40.0
                truth = equivalent_damping_true(float(np.clip(t.level, -20, 150)), t.nominal_amplitude_m or t.amplitude_m,
                                                t.nominal_frequency_hz or t.frequency_hz, temp)
                errs.append(model_c_eq(result.model, t.amplitude_m, t.frequency_hz, t.level) / truth - 1)
            _, mean = evaluate(result.model, tests)
            out[f"{run.name}/{name}"] = {"fit_time_s": elapsed, KEY: mean[KEY],
                                         "c_eq_max_abs_rel_error": float(np.max(np.abs(errs)))}
            print(f"  {name:<9} fit {elapsed:6.2f} s  {KEY} {mean[KEY]:.4f}  c_eq vs simulator truth: max |err| "
                  f"{100 * np.max(np.abs(errs)):.2f} %")
    return out


def input_lag_against_truth(lag_run: Path, level_runs: list[Path]) -> dict:
    """The input lag identified from a run that switches the voltage during the motion (levels from the
    constant-voltage runs), against the lag the simulator's own noise-free chain implies for the same
    model (rig.sim.response: amplifier slew, stack lag, valve; no command transit)."""
    from pzdrig.identify.dataset import load_run
    from pzdrig.identify.input_lag import lag_implied_by
    from pzdrig.rig.sim.response import run_truth_forces

    tests = prepare_dataset(load_sources([*level_runs, lag_run]))
    t0 = time.perf_counter()
    result = fit("spencer", tests, seed=0)
    elapsed = time.perf_counter() - t0
    lag = result.input_lag
    print(f"== sample_logs/{lag_run.name}: spencer fit {elapsed:.2f} s with {[r.name for r in level_runs]}")
    if lag is None:
        print("  input lag: not identified")
        return {"identified": False}
    records = load_run(lag_run).tests
    truth = run_truth_forces(json.loads((lag_run / "run.json").read_text())["steps"], records)
    by_name = {t.name: t for t in tests}
    equivalent = lag_implied_by(result.model, [by_name[r.name] for r in records], truth)
    print(f"  input lag identified {1e3 * lag.tau_s:.2f} ms (se {1e3 * lag.stderr_s:.2f}, 95 % "
          f"{1e3 * lag.ci95_s[0]:.2f}..{1e3 * lag.ci95_s[1]:.2f}) from {len(lag.tests)} switching steps; the "
          f"simulator's chain implies {1e3 * equivalent.tau_s:.2f} ms (the rest: the command path)")
    return {"identified": True, "tau_s": lag.tau_s, "stderr_s": lag.stderr_s, "ci95_s": list(lag.ci95_s),
            "truth_equivalent_tau_s": equivalent.tau_s, "fit_time_s": elapsed}

