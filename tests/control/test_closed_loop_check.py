"""closed_loop_check: an export in the loop vs the simulated PZD physics commanded through the same map."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pzdrig.control.closed_loop_check import (
    closed_loop_check,
    closed_loop_json,
    closed_loop_markdown,
    gap_db,
    model_damper,
)
from pzdrig.control.damper import ideal_damper
from pzdrig.control.readme_tables import SAMPLE_RUN
from pzdrig.control.reference_model import sim_pzd_reference_model
from pzdrig.control.scenarios import get_scenario
from pzdrig.control.validation import validate


@pytest.fixture(scope="module")
def tanh_export(tmp_path_factory) -> tuple[dict, object]:
    """The tanh export of sample_logs/characterisation-sim, as ``pzdrig identify --model tanh`` writes it."""
    from pzdrig.identify.export import write_export
    from pzdrig.identify.jobs import run_identification

    doc = run_identification([str(SAMPLE_RUN)], "tanh", seed=0, make_plots=False).controller_export
    path = tmp_path_factory.mktemp("export") / "tanh.json"
    write_export(doc, path)
    return doc, path


def test_tanh_export_promises_far_more_comfort_than_the_physics_gives(tanh_export) -> None:
    _doc, path = tanh_export
    rows = closed_loop_check(path)
    assert [r["scenario"] for r in rows] == ["seed-fig6", "iso8608-c"]
    for r in rows:
        assert r["law"] == "comfort" and r["model_stable"] and r["sim_pzd_stable"]
        # the model in the loop beats passive; the physics does far less well than the model says
        assert r["model_exposure_h"] > 2.0 * r["passive_exposure_h"]
        assert r["gap_wk_db"] > 3.0, r
        assert r["exposure_ratio"] > 2.0, r
        assert r["gap_wk_db"] == pytest.approx(
            20 * np.log10(r["sim_pzd_acc_k_wk_rms_m_s2"] / r["model_acc_k_wk_rms_m_s2"])
        )
    # on the class C road the true damper under the comfort law is worse than passive
    assert rows[1]["sim_pzd_exposure_h"] < rows[1]["passive_exposure_h"]


def test_rows_equal_the_validation_report_of_the_same_runs(tanh_export) -> None:
    """The same map and law as run_validation(..., sim_pzd=True): a wrong map, law or truth shows here."""
    _doc, path = tanh_export
    row = closed_loop_check(path, scenarios=("seed-fig6",), duration_s=10.0)[0]
    assert row["duration_s"] == 10.0 and row["settle_s"] == 4.0
    report = validate(
        get_scenario("seed-fig6").with_(duration_s=10.0, settle_s=4.0),
        model_damper(path),
        plots="none",
        sim_pzd=True,
    )
    for run, key in (("model", "identified"), ("sim_pzd", "sim_pzd")):
        assert row[f"{run}_exposure_h"] == pytest.approx(report[key]["exposure_reduced_comfort_h"], rel=1e-12)
        assert row[f"{run}_acc_k_wk_rms_m_s2"] == pytest.approx(report[key]["acc_k_wk_rms_m_s2"], rel=1e-12)
        assert row[f"{run}_acc_k_rms_m_s2"] == pytest.approx(report[key]["acc_k_rms_m_s2"], rel=1e-12)
    assert row["passive_exposure_h"] == pytest.approx(report["passive"]["exposure_reduced_comfort_h"])


def test_an_exact_map_at_a_fixed_input_leaves_a_small_gap() -> None:
    """Reference model (the true c_eq at 1 Hz / 22 mm, no lag) at the passive law on the 2.25 Hz case:
    the model is the ideal passive damper, the physics at that fixed voltage is close to it."""
    model = sim_pzd_reference_model(0.0)
    row = closed_loop_check(model, scenarios=("seed-fig6",), law="passive", duration_s=10.0)[0]
    assert row["law"] == "passive"
    assert row["model_acc_k_wk_rms_m_s2"] == pytest.approx(row["passive_acc_k_wk_rms_m_s2"], rel=1e-3)
    assert abs(row["gap_wk_db"]) < 1.0, row
    # the same model under the comfort law: the switching the map does not describe opens the gap
    comfort = closed_loop_check(model, scenarios=("seed-fig6",), duration_s=10.0)[0]
    assert comfort["gap_wk_db"] > 10.0, comfort


def test_path_document_and_model_object_give_the_same_rows(tanh_export) -> None:
    from pzdrig.identify.export import controller_model_from_dict

    doc, path = tanh_export
    kw = {"scenarios": ("seed-fig6",), "duration_s": 3.0}
    by_path = closed_loop_check(path, **kw)[0]
    for other in (doc, str(path), controller_model_from_dict(doc)):
        row = closed_loop_check(other, **kw)[0]
        for key in ("model_acc_k_wk_rms_m_s2", "sim_pzd_acc_k_wk_rms_m_s2", "gap_wk_db"):
            assert row[key] == pytest.approx(by_path[key], rel=1e-12)


def test_bad_inputs_are_named() -> None:
    with pytest.raises(ValueError, match="ideal"):
        closed_loop_check(ideal_damper())
    with pytest.raises(ValueError, match="nope"):
        closed_loop_check(sim_pzd_reference_model(), law="nope")
    with pytest.raises(FileNotFoundError, match="missing.json"):
        closed_loop_check("missing.json")
    with pytest.raises(ValueError, match="unknown"):
        closed_loop_check(sim_pzd_reference_model(), scenarios=("no-such-road",))


def test_renderers() -> None:
    rows = [
        {
            "scenario": "s1", "law": "comfort", "damper": "d", "passive_exposure_h": 0.1,
            "model_exposure_h": 1.31, "model_acc_k_wk_rms_m_s2": 0.325, "model_acc_k_rms_m_s2": 0.476,
            "sim_pzd_exposure_h": 0.387, "sim_pzd_acc_k_wk_rms_m_s2": 0.548, "sim_pzd_acc_k_rms_m_s2": 0.688,
            "gap_wk_db": 4.54, "exposure_ratio": 3.39,
        },
        {
            "scenario": "s2", "law": "comfort", "damper": "d", "passive_exposure_h": 0.2,
            "model_exposure_h": None, "model_acc_k_wk_rms_m_s2": None, "model_acc_k_rms_m_s2": None,
            "sim_pzd_exposure_h": 0.1, "sim_pzd_acc_k_wk_rms_m_s2": 0.8, "sim_pzd_acc_k_rms_m_s2": 1.3,
            "gap_wk_db": None, "exposure_ratio": None,
        },
    ]  # fmt: skip
    md = closed_loop_markdown(rows).splitlines()
    assert len(md) == 4 and md[1].count("|") == md[0].count("|")
    assert md[2] == "| s1 | 0.1 | 1.31, 0.325, 0.476 | 0.387, 0.548, 0.688 | +4.5 | ×3.39 |"
    assert md[3].startswith("| s2 | 0.2 | diverged, diverged, diverged | 0.1, 0.8, 1.3 | — | — |")
    doc = json.loads(json.dumps(closed_loop_json(rows), allow_nan=False))
    assert doc["schema"] == "pzdrig.closed-loop-check/1" and doc["gap_wk_db_max"] == 4.54
    assert doc["rows"][1]["gap_wk_db"] is None
    assert gap_db(0.548, 0.325) == pytest.approx(4.54, abs=0.01)
    assert gap_db(None, 0.3) is None and gap_db(0.3, 0.0) is None
