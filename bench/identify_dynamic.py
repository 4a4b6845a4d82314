"""Issue 12's goals measured: dynamic identification from records made through the service.

1. Simulated PZD: a real ``pzdrig serve --sim`` (uvicorn, temp data dir, operator token) builds the
   ``dynamic-identification`` template over the REST API and runs it; the run directory is read with
   identify's loader (commanded input) and the template's hold-out record (the random step with
   ``holdout_seed``) is left out of every fit. The grey-box ``pzd`` model is fitted with the public
   API ``model_pzd.fit_pzd`` and exported with ``export_pzd.export_document`` (the figures below);
   ``spencer``, ``tanh`` and, when the CLI offers it, ``pzd`` also through ``pzdrig identify RUN
   --input commanded`` / ``pzdrig predict`` on copies of the run directory split at the hold-out (the
   CLI's pzd export is put in the loop too). Goals: held-out RMSE/std(F) <= 0.08, t63 within 1 ms of
   the simulator's measured force after each voltage step, closed loop (comfort law, seed-fig6 and
   iso8608-c; ``control.closed_loop_check``) Wk gap <= 1.5 dB and exposure within x1.5, fit <= 60 s.
   The full run uses the template's defaults but 2 mm r.m.s. random motion (``FULL_FIELDS``).
2. External white-noise records (``tests/identify/id_random.py``: a known Spencer model with a 10 ms
   input lag, CSV + manifest with an input column) through ``pzdrig identify --model spencer``: lag
   value and interval, held-out force RMSE/std through ``pzdrig predict``.
3. No regression (by import of ``bench/identify.py`` and ``bench/identify_sample_logs.py``): UTFSM
   held-out 0.25 Hz and global fit times, c_eq(U) of the sample_logs fits against the simulator's truth.

Usage: python bench/identify_dynamic.py [--quick] [--data-dir DIR] [--keep] [--run-dir RUN] [--skip PARTS];
the last line is one JSON object (exit 1 when a part failed). Full: ~10 min (2.5 min of it the run).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "tests" / "identify"))

import numpy as np  # noqa: E402
from dynamic_records import load_template_run, motion, run_copy, split_holdout, step_of, step_rows  # noqa: E402
from dynamic_service import run_template, sim_service  # noqa: E402
from pzdrig.control.closed_loop_check import closed_loop_check  # noqa: E402
from pzdrig.identify.export_pzd import export_document, validity_from_records  # noqa: E402
from pzdrig.identify.model_pzd import fit_pzd, nrmse  # noqa: E402

PZDRIG = [sys.executable, "-m", "pzdrig.cli"]
QUICK_FIELDS = {"damper_id": "pzd-sim", "level_voltages_v": [0.0, 150.0], "sine_frequency_hz": 2.0,
                "sine_amplitude_mm": 5.0, "sine_warmup_cycles": 0, "sine_cycles": 3, "velocities_mm_s": [20.0, 50.0],
                "amplitude_mm": 10.0, "triangle_cycles": 2, "random_duration_s": 6.0, "random_warmup_s": 0.5,
                "random_rms_mm": 3.0}
FULL_FIELDS = {"damper_id": "pzd-sim"}  # the template defaults
"""The template's defaults but 2 mm r.m.s. random motion: with the default 3 mm the first random record
(PRBS 0/150 V) reaches 0.37 m/s and trips the simulated rig's FORCE_LIMIT (20.1 kN > 20 kN)."""
SKIP_S = 0.2  # s at the start of each record left out of the pzd cost (the fresh model state settles)
GOALS = {"heldout_nrmse": 0.08, "t63_ms": 1.0, "gap_db": 1.5, "exposure_ratio": 1.5, "fit_s": 60.0,
         "utfsm_spencer_fit_s": 10.0}


def cli(*args: str) -> tuple[str, float]:
    """Run ``pzdrig ARGS``; (stdout, wall s); RuntimeError with the output on a non-zero exit."""
    t0 = time.perf_counter()
    proc = subprocess.run([*PZDRIG, *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"pzdrig {' '.join(args[:2])} exited {proc.returncode}: {(proc.stdout + proc.stderr)[-1500:]}")
    return proc.stdout, time.perf_counter() - t0


def cli_models() -> list[str]:
    """The ``--model`` choices of ``pzdrig identify`` (from its --help)."""
    text, _ = cli("identify", "--help")
    start = text.index("--model {") + len("--model {")
    return text[start:text.index("}", start)].split(",")


def cli_fit_and_predict(model: str, train: Path, held: Path, work: Path, *extra: str) -> dict:
    work.mkdir(parents=True, exist_ok=True)
    out = work / f"{model}.json"
    _, fit_wall = cli("identify", str(train), "--model", model, "--out", str(out), *extra)
    stdout, _ = cli("predict", str(out), str(held), "--out", str(work / f"pred-{model}"), "--json", *extra)
    (row,) = json.loads(stdout.strip().splitlines()[-1])["tests"]
    export = json.loads(out.read_text())
    return {"export": str(out), "cli_wall_s": fit_wall, "heldout_nrmse": row.get("nrmse_std"), "heldout_kind": row.get("kind"),
            "input_lag_s": export.get("input_lag_s"), "input_lag_fit": export.get("input_lag_fit")}


def closed_loop(export_path: Path) -> dict:
    """``control.closed_loop_check`` (comfort law, seed-fig6 and iso8608-c): the export vs --sim-pzd."""
    loop = {}
    for row in closed_loop_check(export_path, scenarios=("seed-fig6", "iso8608-c"), law="comfort"):
        loop[row["scenario"]] = {k: row[k] for k in ("model_acc_k_wk_rms_m_s2", "sim_pzd_acc_k_wk_rms_m_s2",
                                                     "model_exposure_h", "sim_pzd_exposure_h", "gap_wk_db",
                                                     "exposure_ratio", "model_stable", "sim_pzd_stable")}
        print(f"  closed loop {row['scenario']}: Wk {row['model_acc_k_wk_rms_m_s2']:.3f} vs sim PZD "
              f"{row['sim_pzd_acc_k_wk_rms_m_s2']:.3f} m/s^2 (gap {row['gap_wk_db']:+.2f} dB), exposure "
              f"{row['model_exposure_h']:.3f} vs {row['sim_pzd_exposure_h']:.3f} h (x{row['exposure_ratio']:.2f})")
    return loop


def part_service(args: argparse.Namespace, data_dir: Path, work: Path) -> dict:
    fields = QUICK_FIELDS if args.quick else FULL_FIELDS
    print(f"== service: pzdrig serve --sim, template dynamic-identification {json.dumps(fields)}", flush=True)
    if args.run_dir:  # a completed run of the template, reused (no service started)
        run_dir = args.run_dir.resolve()
        start = json.loads((run_dir / "run.json").read_text())["start"]
        run = {"sequence": start["sequence"], "run_id": run_dir.name, "run_dir": run_dir, "wall_s": float("nan")}
        print(f"  reusing {run_dir}")
    else:
        with sim_service(data_dir) as api:
            run = run_template(api, "dynamic-identification", fields, timeout_s=1800)
    holdout_seed = int(run["sequence"]["steps"][-1]["excitation"]["seed"])
    records, note = load_template_run(run["run_dir"], work)
    if note:
        print(f"  NOTE: {note}")
    train, held = split_holdout(records, holdout_seed)
    samples = sum(len(r.time_s) for r in train)
    print(f"  run {run['run_id']} completed in {run['wall_s']:.0f} s: {len(records)} records "
          f"({', '.join(motion(r).get('kind', '?') for r in records)}), hold-out {held.name} (seed {holdout_seed}); "
          f"fit on {len(train)} records, {samples} samples", flush=True)
    model = fit_pzd(train, skip_s=SKIP_S)
    fi = model.fit_info
    print(f"  pzd fit {fi['fit_time_s']:.1f} s wall, {fi['fit_cpu_s']:.1f} s CPU, {fi['nfev']} evaluations "
          f"({fi['message']})", flush=True)
    pred_held = model.simulate([held])[0]
    held_nrmse = nrmse(pred_held, held.force_n)
    print(f"  held-out random record: RMSE/std(F) {held_nrmse:.4f} (std(F) {np.std(held.force_n):.0f} N)")
    t_sim = time.perf_counter()
    train_pred = model.simulate(train)
    t_sim = time.perf_counter() - t_sim
    print(f"  one simulation of the training records: {t_sim:.2f} s; the fit took {fi['fit_time_s'] / t_sim:.0f} of them "
          f"({fi['nfev']} evaluations + {len(fi['free'])} per finite-difference Jacobian)")
    steps = [row for r, p in zip(train, train_pred, strict=True) if motion(r).get("kind") == "triangle"
             for row in step_rows(r, p)]
    for s in steps:
        print(f"  {s['velocity_m_s']:+6.3f} m/s {s['step']:>11s}  t63 sim {s['sim_t63_ms']:5.1f} model "
              f"{s['model_t63_ms']:5.1f} ms; t90 sim {s['sim_t90_ms']:5.1f} model {s['model_t90_ms']:5.1f} ms")
    t63_err = [abs(s["model_t63_ms"] - s["sim_t63_ms"]) for s in steps]
    t90_err = [abs(s["model_t90_ms"] - s["sim_t90_ms"]) for s in steps]
    doc = export_document(model, validity=validity_from_records(train),
                          metrics={"held_out": {"nrmse_vs_measured": held_nrmse}})
    export_path = work / "pzd.json"
    export_path.write_text(json.dumps(doc, indent=1))
    loop = closed_loop(export_path)
    train_dir = run_copy(run["run_dir"], work / "run-train", {step_of(r) for r in train})
    held_dir = run_copy(run["run_dir"], work / "run-held", {step_of(held)})
    others = {}
    names = ["spencer", "tanh"] + (["pzd"] if "pzd" in cli_models() else [])
    if "pzd" not in names:
        print("  pzdrig identify --model pzd: not a choice of the CLI yet; fitted above with model_pzd.fit_pzd")
    for name in names:
        try:
            others[name] = cli_fit_and_predict(name, train_dir, held_dir, work, "--input", "commanded")
            print(f"  pzdrig identify --model {name}: {others[name]['cli_wall_s']:.1f} s wall (CLI), held-out "
                  f"RMSE/std(F) {others[name]['heldout_nrmse']:.4f}, input lag {others[name]['input_lag_s']}", flush=True)
        except RuntimeError as exc:
            others[name] = {"error": str(exc)}
            print(f"  pzdrig identify --model {name}: FAILED {exc}")
    if "export" in others.get("pzd", {}):
        print("  the CLI's pzd export in the loop:")
        others["pzd"]["closed_loop"] = closed_loop(Path(others["pzd"]["export"]))
    return {"fields": fields, "run_id": run["run_id"], "run_wall_s": run["wall_s"], "loader_note": note,
            "records": len(records), "train_samples": samples, "holdout": held.name,
            "fit_time_s": fi["fit_time_s"], "fit_cpu_s": fi["fit_cpu_s"], "nfev": fi["nfev"], "fit_cost": fi["cost"],
            "fit_message": fi["message"],
            "heldout_nrmse": held_nrmse, "steps": steps, "train_simulation_s": t_sim,
            "t63_max_abs_error_ms": max(t63_err) if t63_err else None,
            "t63_median_abs_error_ms": float(np.median(t63_err)) if t63_err else None,
            "t63_steps_within_goal": sum(e <= GOALS["t63_ms"] for e in t63_err), "t63_steps": len(t63_err),
            "t90_max_abs_error_ms": max(t90_err) if t90_err else None,
            "closed_loop": loop, "c_eq_n_s_m": [doc["c_min_n_s_per_m"], doc["c_max_n_s_per_m"]],
            "compare": others, "identified": model.values}


def part_white_noise(work: Path, quick: bool) -> dict:
    from id_random import TRUE_LAG_S, random_record, spencer_truth, write_random_manifest

    print("== external white-noise records: known spencer with a lag -> pzdrig identify --model spencer", flush=True)
    truth = spencer_truth()
    train = write_random_manifest(work / "wn-train", {"wn-train": random_record(truth, seed=1, duration_s=20.0)})
    held = write_random_manifest(work / "wn-held", {"wn-held": random_record(truth, seed=2, duration_s=10.0)})
    res = cli_fit_and_predict("spencer", train, held, work / "wn")
    lag = res.get("input_lag_fit") or {}
    ci = lag.get("ci95_s") or [float("nan"), float("nan")]
    res.update({"true_lag_s": TRUE_LAG_S, "lag_s": lag.get("tau_s"), "lag_ci95_s": ci,
                "lag_in_ci": bool(ci[0] <= TRUE_LAG_S <= ci[1])})
    print(f"  lag {1e3 * (lag.get('tau_s') or float('nan')):.2f} ms (95 % {1e3 * ci[0]:.2f} .. {1e3 * ci[1]:.2f}) "
          f"vs true {1e3 * TRUE_LAG_S:.1f} ms; held-out RMSE/std(F) {res['heldout_nrmse']:.4f}; "
          f"CLI {res['cli_wall_s']:.1f} s")
    return res


def _bench_module(name: str):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", ROOT / "bench" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def part_regression() -> dict:
    from identify_common import KEY, MANIFEST
    from identify_sample_logs import sample_logs

    out: dict = {}
    if MANIFEST.is_file():
        real = _bench_module("identify").real_data(quick=True)
        out["utfsm"] = {"heldout_0p25hz": real["heldout_0p25hz"],
                        "spencer_fit_time_s": real["global"]["spencer"]["fit_time_s"],
                        "spencer_scaled_fit_time_s": real["global"]["spencer-scaled"]["fit_time_s"],
                        "in_sample": {k: v["in_sample_" + KEY] for k, v in real["global"].items()}}
    else:
        print(f"== UTFSM: {MANIFEST} absent: skipped")
        out["utfsm"] = {"skipped": f"{MANIFEST} absent"}
    out["sample_logs"] = sample_logs()
    return out


def verdicts(res: dict) -> list[tuple[str, str, object, bool | None]]:
    """(goal, limit, measured, pass) rows; pass None = not measured."""
    g, rows = GOALS, []
    s = res.get("service") or {}
    if s:
        rows.append(("pzd held-out random RMSE/std(F)", f"<= {g['heldout_nrmse']}", s["heldout_nrmse"],
                     s["heldout_nrmse"] <= g["heldout_nrmse"]))
        e = s["t63_max_abs_error_ms"]
        rows.append(("pzd t63 |model - sim| max over steps (ms)", f"<= {g['t63_ms']}", e, None if e is None else e <= g["t63_ms"]))
        rows.append(("pzd t63 |model - sim| median over steps (ms)", f"<= {g['t63_ms']}", s["t63_median_abs_error_ms"], None))
        rows.append(("pzd t63: steps within the goal", f"of {s['t63_steps']}", s["t63_steps_within_goal"], None))
        for sc, r in s["closed_loop"].items():
            ok_gap = r["gap_wk_db"] is not None and abs(r["gap_wk_db"]) <= g["gap_db"]
            ok_x = r["exposure_ratio"] is not None and 1 / g["exposure_ratio"] <= r["exposure_ratio"] <= g["exposure_ratio"]
            rows.append((f"closed loop {sc} Wk gap (dB)", f"|.| <= {g['gap_db']}", r["gap_wk_db"], ok_gap))
            rows.append((f"closed loop {sc} exposure ratio", f"within x{g['exposure_ratio']}", r["exposure_ratio"], ok_x))
        rows.append(("pzd fit time over the template's records (s wall)", f"<= {g['fit_s']}", s["fit_time_s"],
                     s["fit_time_s"] <= g["fit_s"]))
    c = (s.get("compare") or {}).get("pzd") or {}
    if "heldout_nrmse" in c:
        rows.append(("CLI pzd (pzdrig identify RUN --model pzd): held-out", f"<= {g['heldout_nrmse']}",
                     c["heldout_nrmse"], c["heldout_nrmse"] <= g["heldout_nrmse"]))
        rows.append(("CLI pzd: fit wall incl. loading and export (s)", f"<= {g['fit_s']}", c["cli_wall_s"],
                     c["cli_wall_s"] <= g["fit_s"]))
        for sc, r in (c.get("closed_loop") or {}).items():
            rows.append((f"CLI pzd closed loop {sc} gap dB / exposure x", f"{g['gap_db']} / x{g['exposure_ratio']}",
                         f"{r['gap_wk_db']:+.2f} / x{r['exposure_ratio']:.2f}",
                         abs(r["gap_wk_db"]) <= g["gap_db"] and 1 / g["exposure_ratio"] <= r["exposure_ratio"] <= g["exposure_ratio"]))
    w = res.get("white_noise") or {}
    if w and "lag_s" in w:
        rel = abs(w["lag_s"] / w["true_lag_s"] - 1)
        rows.append(("white noise: lag |error| / true lag (10 ms)", "(no goal given)", rel, None))
        rows.append(("white noise: true lag inside the 95 % interval", "inside", w["lag_in_ci"], w["lag_in_ci"]))
        rows.append(("white noise: held-out RMSE/std(F)", "(no goal given)", w["heldout_nrmse"], None))
    u = (res.get("regression") or {}).get("utfsm") or {}
    if "spencer_fit_time_s" in u:
        rows.append(("UTFSM global spencer fit (s)", f"<= {g['utfsm_spencer_fit_s']}", u["spencer_fit_time_s"],
                     u["spencer_fit_time_s"] <= g["utfsm_spencer_fit_s"]))
        rows.append(("UTFSM held-out 0.25 Hz spencer-scaled", "no regression (README 0.066)",
                     u["heldout_0p25hz"].get("spencer-scaled"), None))
    for key, r in ((res.get("regression") or {}).get("sample_logs") or {}).items():
        if isinstance(r, dict) and "c_eq_max_abs_rel_error" in r:
            rows.append((f"sample_logs {key}: c_eq(U) max |rel. error| vs truth", "no regression (README)",
                         r["c_eq_max_abs_rel_error"], None))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a shrunk template (smoke run, about a minute of motion)")
    ap.add_argument("--data-dir", type=Path, default=None, help="service data dir (default: a temp dir)")
    ap.add_argument("--keep", action="store_true", help="keep the temp dirs (run, manifests, exports)")
    ap.add_argument("--run-dir", type=Path, default=None,
                    help="score a completed dynamic-identification run directory instead of starting the service")
    ap.add_argument("--skip", default="", help="comma list of parts to skip: service,white-noise,regression")
    args = ap.parse_args(argv)
    skip = set(filter(None, args.skip.split(",")))
    tmp = Path(tempfile.mkdtemp(prefix="pzdrig-bench-dynamic-"))
    data_dir = args.data_dir or tmp / "data"
    res: dict = {"quick": args.quick, "load_average": [round(x, 2) for x in __import__("os").getloadavg()]}
    failures = []
    try:
        for part, fn in (("service", lambda: part_service(args, data_dir, tmp)),
                         ("white-noise", lambda: part_white_noise(tmp, args.quick)),
                         ("regression", part_regression)):
            if part in skip:
                continue
            try:
                res[part.replace("-", "_")] = fn()
            except Exception as exc:  # noqa: BLE001 - a failed part is reported, the others still run
                failures.append(f"{part}: {type(exc).__name__}: {exc}")
                print(f"== {part} FAILED: {type(exc).__name__}: {exc}", flush=True)
    finally:
        if args.keep:
            print(f"kept {tmp}")
        else:
            import shutil
            shutil.rmtree(tmp, ignore_errors=True)
    print("== goals")
    rows = verdicts(res)
    for goal, limit, value, ok in rows:
        shown = f"{value:.4g}" if isinstance(value, float) else str(value)
        print(f"  {goal:<55s} {limit:<28s} {shown:>10s}  {'n/a' if ok is None else 'PASS' if ok else 'FAIL'}")
    res["goals"] = [{"goal": a, "limit": b, "value": c, "pass": d} for a, b, c, d in rows]
    res["failures"] = failures
    print(json.dumps(res, default=float))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
