"""Input lag on the simulated rig: how repeatable the identified lag is over fresh recordings.

Records ``--runs`` fresh switching characterisations on the in-process simulated rig through the real
run engine (`service.tools.record_sample_logs.record`: 8 steps, each alternating its voltage and
77.143 V every ``--half-period-s``), identifies spencer with the committed
`sample_logs/characterisation-sim` for the levels, and prints per run: the commands' spacing on the
sample clock (against the half period), the identified lag with its 95 % interval, and the lag the
simulator's own noise-free chain implies (`rig.sim.response`). Ends with one JSON line.

Usage: python bench/input_lag.py [--runs 3] [--half-period-s 0.35] [--input measured|commanded]
(about 1.5 min per run). The lag is fitted on identify's default input (the stack voltage measured on the
sample clock where the run recorded it) or the one named; the simulator's chain from the commands.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pzdrig.identify.dataset import load_run, load_sources  # noqa: E402
from pzdrig.identify.fitting import fit  # noqa: E402
from pzdrig.identify.input_lag import lag_implied_by  # noqa: E402
from pzdrig.identify.jobs import prepare_dataset  # noqa: E402
from pzdrig.rig.sim.response import run_truth_forces  # noqa: E402
from pzdrig.service.tools.record_sample_logs import record  # noqa: E402

LEVELS_RUN = ROOT / "sample_logs" / "characterisation-sim"
SWITCH_V = 77.143


def one_run(out: Path, half_period_s: float, input_source: str | None) -> dict:
    run_dir = record(out, "switching", 8, 4, 2, 1000.0, SWITCH_V, half_period_s)
    doc = json.loads((run_dir / "run.json").read_text())
    spacing = np.concatenate([np.diff([c["time_s"] for c in s["voltage_commands"][1:]])
                              for s in doc["steps"] if s.get("voltage_commands")])
    tests = prepare_dataset(load_sources([LEVELS_RUN, run_dir], input_source=input_source))
    started = time.perf_counter()
    result = fit("spencer", tests, seed=0)
    fit_s = time.perf_counter() - started
    lag = result.input_lag
    records = load_run(run_dir, input_source="commanded").tests  # the truth needs the commands
    by_name = {t.name: t for t in tests}
    truth = lag_implied_by(result.model, [by_name[r.name] for r in records], run_truth_forces(doc["steps"], records))
    row = {"commands": int(len(spacing) + 1), "spacing_mean_s": float(np.mean(spacing)),
           "spacing_std_s": float(np.std(spacing)), "spacing_max_dev_s": float(np.max(np.abs(spacing - half_period_s))),
           "tau_s": lag.tau_s if lag else None, "stderr_s": lag.stderr_s if lag else None,
           "ci95_s": list(lag.ci95_s) if lag else None, "truth_equivalent_tau_s": truth.tau_s if truth else None,
           "fit_time_s": fit_s}
    print(f"  commands {row['commands']}: spacing {1e3 * row['spacing_mean_s']:.2f} ms "
          f"(std {1e3 * row['spacing_std_s']:.2f}, max |dev| {1e3 * row['spacing_max_dev_s']:.2f} ms); lag "
          + (f"{1e3 * lag.tau_s:.2f} ms (95 % {1e3 * lag.ci95_s[0]:.2f}..{1e3 * lag.ci95_s[1]:.2f})" if lag
             else "not identified")
          + (f"; simulator chain {1e3 * truth.tau_s:.2f} ms" if truth else ""), flush=True)
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--half-period-s", type=float, default=0.35)
    parser.add_argument("--input", choices=("measured", "commanded"), default=None,
                        help="input to fit the lag on (default: identify's, measured where recorded)")
    args = parser.parse_args()
    if not (LEVELS_RUN / "run.json").is_file():
        print(f"{LEVELS_RUN} absent: skipped")
        print(json.dumps({"bench": "input_lag", "skipped": str(LEVELS_RUN)}))
        return 0
    print(f"== input lag over {args.runs} fresh switching runs (half period {args.half_period_s:g} s)")
    rows = []
    for k in range(args.runs):
        with tempfile.TemporaryDirectory(prefix="pzdrig-input-lag-") as tmp:
            print(f" run {k + 1}:", flush=True)
            rows.append(one_run(Path(tmp), args.half_period_s, args.input))
    taus = [r["tau_s"] for r in rows if r["tau_s"] is not None]
    truths = [r["truth_equivalent_tau_s"] for r in rows if r["truth_equivalent_tau_s"] is not None]
    inside = sum(r["ci95_s"][0] <= r["truth_equivalent_tau_s"] <= r["ci95_s"][1] for r in rows
                 if r["ci95_s"] and r["truth_equivalent_tau_s"] is not None)
    if taus:
        print(f"  identified {1e3 * np.mean(taus):.2f} ms (sd {1e3 * np.std(taus):.2f} over {len(taus)} runs); "
              f"simulator chain {1e3 * np.mean(truths):.2f} ms; inside the 95 % interval in {inside}/{len(rows)}")
    print(json.dumps({"bench": "input_lag", "input": args.input or "default", "runs": rows,
                      "tau_mean_s": float(np.mean(taus)) if taus else None,
                      "tau_sd_s": float(np.std(taus)) if taus else None, "truth_inside_ci": inside}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
