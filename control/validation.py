"""Closed-loop validation report: passive, ideal damper and identified damper on one scenario.

Entry point for the service (``POST /api/v1/validations``) and the CLI::

    run_validation(scenario: str, controller_model_path: Path | None, *, plots="base64") -> dict

See control/README.md for the report's fields.
"""

from __future__ import annotations

import base64
import math
from pathlib import Path

from pzdrig.control import plots as plotting
from pzdrig.control.damper import DamperInLoop, damper_from_controller_model, ideal_damper, sim_pzd_damper
from pzdrig.control.halfcar import HalfCarParams
from pzdrig.control.metrics import compute_metrics, validity_check
from pzdrig.control.scenarios import Scenario, get_scenario
from pzdrig.control.simulate import simulate

REPORT_SCHEMA = "pzdrig.validation-report/1"


def load_identified_damper(path: Path) -> DamperInLoop:
    """Load a ``pzdrig.controller-model/1`` export through ``identify.export`` and wrap it for the loop."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"controller model file {path} does not exist")
    try:
        from pzdrig.identify.export import load_controller_model
    except ImportError as exc:  # identify area not delivered yet
        raise RuntimeError(
            f"cannot load {path}: identify.export.load_controller_model is unavailable ({exc})"
        ) from exc
    return damper_from_controller_model(load_controller_model(path), name=f"identified:{path.name}")


def _gain(passive: dict, controlled: dict) -> dict:
    def ratio(key: str) -> float | None:
        p, c = passive[key], controlled[key]
        return c / p if p and c is not None else None

    def db(key: str) -> float | None:
        p, c = passive[key], controlled[key]
        return 20.0 * math.log10(p / c) if p and c else None

    return {
        "exposure_ratio": ratio("exposure_reduced_comfort_h"),
        "acc_k_w1985_reduction_db": db("acc_k_w1985_rms_m_s2"),
        "acc_k_wk_reduction_db": db("acc_k_wk_rms_m_s2"),
        "wheel_force_indicator_ratio": ratio("wheel_force_indicator_w"),
    }


def _damper_info(d: DamperInLoop) -> dict:
    return {
        "name": d.name,
        "c_min_n_s_m": d.c_min_n_s_m,
        "c_max_n_s_m": d.c_max_n_s_m,
        "input_lag_s": d.input_lag_s,
        "input_range": [float(d.u_grid[0]), float(d.u_grid[-1])] if d.u_grid.size else None,
        "model": d.model_name,
    }


def _params_info(p: HalfCarParams) -> dict:
    return {**p.to_dict(), "natural_frequencies_hz": p.natural_frequencies_hz().tolist()}


def validate(
    scenario: Scenario, identified: DamperInLoop | None = None, plots: str = "base64", sim_pzd: bool = False
) -> dict:
    """Run the scenario's passive baseline, its law with the ideal damper and, if given, the identified one.

    ``sim_pzd``: also run the law with the rig.sim PZD physics as the damper (the truth for a model
    identified on the simulated rig), commanded through the identified export's c -> U map, or the
    reference model's map when no export is given.
    """
    if plots not in ("base64", "bytes", "none"):
        raise ValueError(f"plots={plots!r} must be 'base64', 'bytes' or 'none'")
    road = scenario.road_input()
    ideal = ideal_damper(
        identified.c_min_n_s_m if identified else 750.0, identified.c_max_n_s_m if identified else 45000.0
    )
    runs = {
        "passive": simulate(scenario.params, road, scenario.passive),
        "ideal": simulate(scenario.params, road, scenario.controlled, ideal),
    }
    if identified is not None:
        runs["identified"] = simulate(scenario.params, road, scenario.controlled, identified)
    truth = None
    if sim_pzd:
        if identified is not None:
            controller_map = identified
        else:
            from pzdrig.control.reference_model import sim_pzd_reference_model

            controller_map = damper_from_controller_model(sim_pzd_reference_model(), "reference-sim-pzd")
        truth = sim_pzd_damper(controller_map)
        runs["sim_pzd"] = simulate(scenario.params, road, scenario.controlled, truth)
    metrics = {k: compute_metrics(r, scenario.settle_s) for k, r in runs.items()}
    controlled_key = "identified" if identified is not None else "ideal"
    report = {
        "schema": REPORT_SCHEMA,
        "scenario": scenario.name,
        "description": scenario.description,
        "scenario_parameters": scenario.info,
        "vehicle": _params_info(scenario.params),
        "law": {"controlled": scenario.controlled.law.name.lower(), **vars(scenario.controlled), "law": None},
        "passive_law": {"c_passive_n_s_m": scenario.passive.c_passive_n_s_m},
        "time": {"dt_s": scenario.dt_s, "duration_s": scenario.duration_s, "settle_s": scenario.settle_s},
        "dampers": {
            "ideal": _damper_info(ideal),
            "identified": _damper_info(identified) if identified else None,
            "sim_pzd": _damper_info(truth) if truth else None,
        },
        "passive": metrics["passive"],
        "ideal": metrics["ideal"],
        "identified": metrics.get("identified"),
        "sim_pzd": metrics.get("sim_pzd"),
        "controlled": metrics[controlled_key],
        "controlled_damper": controlled_key,
        "comfort_gain": {
            "ideal": _gain(metrics["passive"], metrics["ideal"]),
            "identified": _gain(metrics["passive"], metrics["identified"])
            if identified is not None
            else None,
            "sim_pzd": _gain(metrics["passive"], metrics["sim_pzd"]) if truth is not None else None,
        },
        "exposure_passive_h": metrics["passive"]["exposure_reduced_comfort_h"],
        "exposure_controlled_h": metrics[controlled_key]["exposure_reduced_comfort_h"],
        "exposure_table_limits_h": [1.0 / 60.0, 24.0],
        "identified_validity": (
            validity_check(runs["identified"], identified.validity, scenario.settle_s) if identified else None
        ),
        "warnings": [],
    }
    for key, m in metrics.items():
        if not m["stable"]:
            report["warnings"].append(f"the {key} run diverged (travel or a_K beyond the plausible range)")
    if identified is not None:
        report["warnings"] += report["identified_validity"]["warnings"]
    del report["law"]["law"]
    if plots != "none":
        t1 = scenario.duration_s
        t0 = max(scenario.settle_s, t1 - 4.0)
        labels = {
            "passive": "passive",
            "ideal": "controlled, ideal damper",
            "identified": "controlled, identified damper",
            "sim_pzd": "controlled, simulated PZD physics",
        }
        png = {
            "acc_k_time": plotting.acc_k_time_plot(
                {labels[k]: r for k, r in runs.items()},
                t0,
                t1,
                title=f"{scenario.name}: {scenario.description}",
            )
        }
        report["plots"] = (
            png if plots == "bytes" else {k: base64.b64encode(v).decode("ascii") for k, v in png.items()}
        )
        report["plots_format"] = "png" if plots == "bytes" else "png-base64"
    return report


def run_validation(
    scenario: str, controller_model_path: Path | None = None, *, plots: str = "base64", sim_pzd: bool = False
) -> dict:
    """Validation report for a named scenario, with the identified model from ``controller_model_path``.

    ``plots``: "base64" (default; the whole report is JSON-able), "bytes" (raw PNG bytes) or "none".
    ``sim_pzd``: also run the simulated PZD's own physics in the loop (about 1 s more per 25 s simulated).
    Raises ValueError for an unknown scenario or a bad model file, FileNotFoundError for a missing one.
    """
    identified = load_identified_damper(controller_model_path) if controller_model_path is not None else None
    return validate(get_scenario(scenario), identified, plots=plots, sim_pzd=sim_pzd)
