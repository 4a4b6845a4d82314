"""Closed-loop gap of an identified export: the model in the loop vs the simulated PZD physics
commanded through the same c -> U map (``control.closed_loop_check``), per scenario.

Default export: the tanh model fitted here from ``sample_logs/characterisation-sim`` exactly as
``pzdrig identify sample_logs/characterisation-sim --model tanh`` does (seed 0). Prints the table
"scenario | model in the loop | simulated PZD physics, same map | gap" (exposure in h, Wk r.m.s. at K
in m/s^2, gap in dB = 20 log10(Wk physics / Wk model), exposure ratio model / physics), then the
full Markdown table, and ends with one JSON line (rows, wall times of the fit and of the check).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pzdrig.control.closed_loop_check import (  # noqa: E402
    DEFAULT_SCENARIOS,
    closed_loop_check,
    closed_loop_json,
    closed_loop_markdown,
)
from pzdrig.control.readme_tables import SAMPLE_RUN  # noqa: E402


def _fit(model: str) -> dict:
    from pzdrig.identify.jobs import run_identification

    return run_identification([str(SAMPLE_RUN)], model, seed=0, make_plots=False).controller_export


def _cell(exposure: float | None, wk: float | None) -> str:
    if exposure is None or wk is None:
        return "diverged"
    return f"{exposure:.3g} h, Wk {wk:.3g} m/s2"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--damper", type=Path, default=None, help="controller export (default: fit tanh)")
    ap.add_argument("--model", default="tanh", help="model to fit from sample_logs when no --damper")
    ap.add_argument(
        "--scenario", action="append", default=None, help=f"repeatable; default {DEFAULT_SCENARIOS}"
    )
    ap.add_argument("--law", default="comfort", help="control law (LawSpec.named), default comfort")
    ap.add_argument("--duration", type=float, default=None, help="shorten every scenario to this (s)")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    model = args.damper if args.damper is not None else _fit(args.model)
    fit_s = time.perf_counter() - t0
    source = str(args.damper) if args.damper is not None else f"{args.model} fitted from {SAMPLE_RUN.name}"
    t0 = time.perf_counter()
    rows = closed_loop_check(
        model, tuple(args.scenario or DEFAULT_SCENARIOS), args.law, duration_s=args.duration
    )
    check_s = time.perf_counter() - t0

    print(f"export: {source}; law {rows[0]['law']}")
    head = ("scenario", "model in the loop", "simulated PZD physics, same map", "gap")
    table = [
        (
            r["scenario"],
            _cell(r["model_exposure_h"], r["model_acc_k_wk_rms_m_s2"]),
            _cell(r["sim_pzd_exposure_h"], r["sim_pzd_acc_k_wk_rms_m_s2"]),
            "n/a"
            if r["gap_wk_db"] is None
            else f"{r['gap_wk_db']:+.1f} dB, exposure x{r['exposure_ratio']:.3g}",
        )
        for r in rows
    ]
    widths = [max(len(x[i]) for x in (head, *table)) for i in range(4)]
    for line in (head, *table):
        print(" | ".join(c.ljust(w) for c, w in zip(line, widths, strict=True)))
    print()
    print(closed_loop_markdown(rows), end="")
    doc = closed_loop_json(rows)
    doc.update(
        export=source,
        fit_wall_s=round(fit_s, 3) if args.damper is None else None,
        check_wall_s=round(check_s, 3),
    )
    print(json.dumps(doc, allow_nan=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
