"""Identification from white-noise records: fit time and recovery on a few minutes of 2 kHz records.

Three band-limited random records (displacement 0.2..5 Hz, 5 mm RMS; input 0..20 Hz around 1 V, 0..2 V)
of ``--seconds`` each at ``--rate-hz`` from the known Spencer model of tests/identify/id_random.py
(input lag 10 ms), 1 % force noise; a global ``spencer`` fit over all three (decimated to 1 kHz,
chunked windows: identify.windows), then the prediction of a fourth, held-out record. Prints the fit
time, the lag and its interval, the held-out NRMSE = RMSE/std(F); the last line is one JSON object.

Usage: python bench/identify_random.py [--seconds 60] [--rate-hz 2000] [--model spencer]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "identify"))

from id_random import TRUE_LAG_S, random_record, spencer_truth, write_random_manifest  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="length of each training record (s)")
    parser.add_argument("--rate-hz", type=float, default=2000.0)
    parser.add_argument("--records", type=int, default=3)
    parser.add_argument("--model", default="spencer")
    args = parser.parse_args()
    from pzdrig.identify.dataset import load_sources
    from pzdrig.identify.fitting import fit
    from pzdrig.identify.jobs import prepare_dataset
    from pzdrig.identify.validation import evaluate

    truth = spencer_truth()
    with tempfile.TemporaryDirectory() as tmp:
        train = write_random_manifest(Path(tmp) / "train", {
            f"wn{i}": random_record(truth, seed=10 + i, duration_s=args.seconds, rate_hz=args.rate_hz)
            for i in range(args.records)})
        held = write_random_manifest(Path(tmp) / "held", {
            "held": random_record(truth, seed=99, duration_s=min(args.seconds, 30.0), rate_hz=args.rate_hz)})
        tests = prepare_dataset(load_sources([train]))
        held_tests = prepare_dataset(load_sources([held]))
    started = time.perf_counter()
    result = fit(args.model, tests, seed=0)
    wall = time.perf_counter() - started
    _rows, held_mean = evaluate(result.model, held_tests)
    lag = result.input_lag
    out = {"records": args.records, "seconds_each": args.seconds, "rate_hz": args.rate_hz, "model": args.model,
           "fit_wall_s": round(wall, 2), "fit_time_s": round(result.fit_time_s, 2), "nfev": result.nfev,
           "true_lag_ms": 1e3 * TRUE_LAG_S, "lag_ms": None if lag is None else round(1e3 * lag.tau_s, 3),
           "lag_ci95_ms": None if lag is None else [round(1e3 * c, 3) for c in lag.ci95_s],
           "heldout_nrmse_std": round(held_mean["nrmse_std"], 4),
           "heldout_low_velocity_rmse_over_std": round(held_mean["low_velocity_rmse_over_std"], 4),
           "heldout_peak_error": round(held_mean["peak_error"], 4)}
    print(f"{args.records} x {args.seconds:g} s at {args.rate_hz:g} Hz, {args.model}: fit {wall:.1f} s "
          f"({result.nfev} window simulations); lag {out['lag_ms']} ms (true {out['true_lag_ms']:g}), "
          f"95 % {out['lag_ci95_ms']}; held-out RMSE/std(F) {out['heldout_nrmse_std']}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
