"""``pzdrig identify --model pzd`` through ``pzdrig.cli.main`` on short simulated-PZD records (a CSV
manifest), its report's closed-loop table (``--damper`` beside ``--sim-pzd``), ``pzdrig predict --json``
with the pzd export; the closed-loop note for an export in amperes; the refused measured input."""

from __future__ import annotations

import json
import re

from pzd_cli_records import short_pzd_records, write_pzd_manifest
from pzdrig.identify.closed_loop_section import closed_loop_section, not_applicable_reason
from pzdrig.identify.export import controller_model_from_dict
from pzdrig.rig.sim import records as rec

from pzdrig.cli import main

NUMBER = r"[-+0-9.e]+"


def test_pzd_identify_report_closed_loop_and_predict(tmp_path, capsys) -> None:
    records = short_pzd_records()
    manifest = write_pzd_manifest(tmp_path / "data", records)
    out = tmp_path / "pzd.json"
    rc = main(["identify", str(manifest), "--model", "pzd", "--out", str(out), "--max-nfev", "40",
               "--closed-loop-duration-s", "5"])
    report = capsys.readouterr().out
    assert rc == 0, report
    doc = json.loads(out.read_text())
    assert doc["model"]["name"] == "pzd" and doc["input"]["unit"] == "V"
    assert -20.0 <= doc["input"]["min"] < doc["input"]["max"] <= 150.0
    assert controller_model_from_dict(doc).c_max > controller_model_from_dict(doc).c_min > 0
    # metrics of every kind in the report: a sine, a random and a step record (t63/t90 measured/predicted)
    assert re.search(r"record-0\s+random\s+" + NUMBER, report) and re.search(r"record-1\s+steps", report)
    assert re.search(r"record-1\s+steps.*\d+\.\d+/\d+\.\d+", report), report
    loop = report[report.index("[[Closed loop]]"):]
    for scenario in ("seed-fig6", "iso8608-c"):
        assert re.search(rf"{scenario}\s+--damper\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}\s+True", loop), loop
    sims = re.findall(rf"--sim-pzd\s+({NUMBER})\s+({NUMBER})\s+({NUMBER})\s+True", loop)
    assert len(sims) == 2 and all(float(v) > 0 for row in sims for v in row), loop
    assert "check time" in loop and "10 s simulated" in loop
    # predict: a held-out random record (other seeds and band) and the step record
    other = write_pzd_manifest(tmp_path / "held", [rec.held_out_record(2.0, seed=7), records[1]])
    rc = main(["predict", str(out), str(other), "--out", str(tmp_path / "pred"), "--json"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert rc == 0
    pred = json.loads(lines[-1])
    assert pred["model"] == "pzd" and [t["kind"] for t in pred["tests"]] == ["random", "steps"]
    assert pred["tests"][0]["nrmse_std"] < 0.05, pred  # measured 0.005 after 32 evaluations
    steps = pred["tests"][1]
    assert steps["steps_scored"] >= 1 and steps["t63_error_ms"] <= 2.0 and steps["t90_error_ms"] <= 3.0, steps
    assert (tmp_path / "pred" / "record-1.csv").exists()


def test_pzd_refuses_the_measured_input(tmp_path, capsys) -> None:
    rc = main(["identify", str(tmp_path / "missing.toml"), "--model", "pzd", "--out", str(tmp_path / "m.json"),
               "--input", "measured"])
    err = capsys.readouterr().err
    assert rc == 2 and "commanded" in err and "--input measured is not supported" in err


def test_report_of_an_amperes_fit_says_the_check_does_not_apply(tmp_path, capsys) -> None:
    records = short_pzd_records(duration_s=1.5)
    manifest = write_pzd_manifest(tmp_path / "data", records, unit="A")
    rc = main(["identify", str(manifest), "--model", "viscous", "--out", str(tmp_path / "mr.json")])
    report = capsys.readouterr().out
    assert rc == 0, report
    loop = report[report.index("[[Closed loop]]"):]
    assert "does not apply" in loop and "in 'A', not a voltage" in loop and "--sim-pzd " not in loop


def test_closed_loop_section_skipped_and_out_of_range() -> None:
    doc = {"input": {"name": "stack_voltage", "unit": "V", "min": -20.0, "max": 200.0}}
    assert "leaves the PZD's -20..150 V" in not_applicable_reason(doc)
    assert not_applicable_reason({"input": {"unit": "V", "min": 0.0, "max": 150.0}}) is None
    section = closed_loop_section({"input": {"unit": "V", "min": 0.0, "max": 150.0}}, enabled=False)
    assert not section["applies"] and section["rows"] == [] and "skipped" in section["note"]
    broken = closed_loop_section({"schema": "pzdrig.controller-model/1", "model": {"name": "x", "coeffs": []},
                                  "input": {"unit": "V", "min": 0.0, "max": 150.0}})
    assert not broken["applies"] and broken["note"].startswith("failed: ModelFileError")


def test_service_job_call_accepts_pzd(tmp_path) -> None:
    """The service job's call (``service/jobs/identification.py``: sources, model, data_dir, seed, progress)
    with model "pzd": a JSON-able result with the closed-loop rows of both scenarios, progress 0..1."""
    from pzdrig.identify.jobs import MODEL_CHOICES, run_identification
    from pzdrig.service.jsonable import jsonable

    assert "pzd" in MODEL_CHOICES
    manifest = write_pzd_manifest(tmp_path / "data", short_pzd_records(duration_s=1.5, seed=6))
    seen: list[float] = []
    result = run_identification([manifest], "pzd", tmp_path, 0, lambda f, _m: seen.append(f))
    doc = json.loads(json.dumps(jsonable(result.to_dict())))
    assert doc["model"] == "pzd" and doc["fit"]["nfev"] > 0 and doc["controller_export"]["model"]["name"] == "pzd"
    loop = doc["closed_loop"]
    assert loop["applies"] and [r["scenario"] for r in loop["rows"]] == ["seed-fig6", "iso8608-c"]
    assert all(r["model_acc_k_wk_rms_m_s2"] > 0 and r["sim_pzd_acc_k_wk_rms_m_s2"] > 0 for r in loop["rows"])
    assert loop["simulated_s"] == 85.0 and loop["time_s"] > 0
    assert seen == sorted(seen) and seen[-1] == 1.0 and "c_eq.png" not in result.plots
