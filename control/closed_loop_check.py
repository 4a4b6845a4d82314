"""Closed-loop check of an identified model: the model in the loop against the simulated PZD's own
physics (``rig.sim``) commanded through the same c -> U map, side by side.

For a model identified on the simulated rig the second run is the truth, so the difference is what
the identification leaves out as the controller sees it::

    closed_loop_check(model, scenarios=("seed-fig6", "iso8608-c"), law="comfort") -> list[dict]
    closed_loop_markdown(rows) -> str        # Markdown table
    closed_loop_json(rows) -> dict           # JSON-able document (schema pzdrig.closed-loop-check/1)

``model``: a ``pzdrig.controller-model/1`` file (str or Path), its parsed document (dict), an
``identify.export.ControllerModel`` (or any object with its attributes, e.g.
``control.reference_model.ReferenceViscousModel``) or a model ``DamperInLoop``. Cost: about 0.1 s
per scenario for the model and 1 s per 25 s simulated for the PZD physics (50 sub-steps per 1 ms).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pzdrig.control.damper import DamperInLoop, damper_from_controller_model, sim_pzd_damper
from pzdrig.control.metrics import compute_metrics
from pzdrig.control.scenarios import get_scenario
from pzdrig.control.simulate import LawSpec, simulate

CHECK_SCHEMA = "pzdrig.closed-loop-check/1"
DEFAULT_SCENARIOS = ("seed-fig6", "iso8608-c")
#: per run: metric key of control.metrics -> column suffix
_RUN_FIELDS = {
    "exposure_reduced_comfort_h": "exposure_h",
    "acc_k_wk_rms_m_s2": "acc_k_wk_rms_m_s2",
    "acc_k_rms_m_s2": "acc_k_rms_m_s2",
    "stable": "stable",
}


def model_damper(model: Any, name: str | None = None) -> DamperInLoop:
    """A model damper for the loop from a path, an export document, a ControllerModel or a DamperInLoop."""
    if isinstance(model, DamperInLoop):
        if model.ideal or model.sim_pzd is not None:
            raise ValueError(f"closed_loop_check needs a model damper with a c -> U map, not {model.name!r}")
        return model
    if isinstance(model, (str, Path)):
        from pzdrig.control.validation import load_identified_damper

        return load_identified_damper(Path(model))
    if isinstance(model, dict):
        from pzdrig.identify.export import controller_model_from_dict

        model = controller_model_from_dict(model)
    return damper_from_controller_model(
        model, name or f"identified:{getattr(model, 'name', type(model).__name__)}"
    )


def _law(law: str | LawSpec) -> LawSpec:
    return law if isinstance(law, LawSpec) else LawSpec.named(law)


def _ratio(num: float | None, den: float | None) -> float | None:
    return num / den if num is not None and den else None


def gap_db(truth: float | None, model: float | None) -> float | None:
    """20 log10(truth / model) of two r.m.s. values (dB); None when either is None or 0."""
    return 20.0 * math.log10(truth / model) if truth and model else None


def closed_loop_check(
    model: Any,
    scenarios: Sequence[str] = DEFAULT_SCENARIOS,
    law: str | LawSpec = "comfort",
    *,
    duration_s: float | None = None,
    substeps: int = 50,
) -> list[dict]:
    """One row per scenario: passive baseline, the model in the loop, the PZD physics with its map.

    Row fields: ``scenario``, ``law``, ``duration_s``, ``settle_s``, ``damper`` (the model's name),
    ``passive_exposure_h``, ``passive_acc_k_wk_rms_m_s2``, and for ``model_`` / ``sim_pzd_``:
    ``exposure_h`` (ISO 2631 reduced comfort, h, clipped to [1/60, 24]), ``acc_k_wk_rms_m_s2`` (Wk
    r.m.s. of a_K), ``acc_k_rms_m_s2`` and ``stable``; then ``gap_wk_db`` = 20 log10(Wk sim_pzd /
    Wk model) (> 0: the model promises more comfort than the physics gives) and ``exposure_ratio`` =
    exposure model / exposure sim_pzd (> 1: the same). None where a run diverged.
    ``duration_s`` shortens every scenario (the settle time is kept below it); ``law``: a
    ``LawSpec`` or a name of ``LawSpec.named`` (e.g. "comfort", "passive", "skyhook").
    """
    damper = model_damper(model)
    truth = sim_pzd_damper(damper, substeps=substeps)
    spec = _law(law)
    rows = []
    for name in scenarios:
        sc = get_scenario(name)
        if duration_s is not None:
            sc = sc.with_(duration_s=duration_s, settle_s=min(sc.settle_s, 0.4 * duration_s))
        road = sc.road_input()
        runs = {
            "passive": simulate(sc.params, road, sc.passive),
            "model": simulate(sc.params, road, spec, damper),
            "sim_pzd": simulate(sc.params, road, spec, truth),
        }
        m = {k: compute_metrics(r, sc.settle_s) for k, r in runs.items()}
        rows.append(
            gap_row(
                name, spec, sc.duration_s, sc.settle_s, damper.name, m["passive"], m["model"], m["sim_pzd"]
            )
        )
    return rows


def law_label(spec: LawSpec) -> str:
    """'comfort' for the optimal law at alpha 1, 'optimal alpha=A' for a blend, else the law's name."""
    if spec.law.name != "OPTIMAL":
        return spec.law.name.lower().replace("_", "-")
    return "comfort" if spec.alpha == 1.0 else f"optimal alpha={spec.alpha:g}"


def gap_row(
    scenario: str,
    law: LawSpec,
    duration_s: float,
    settle_s: float,
    damper_name: str,
    passive: dict,
    model: dict,
    sim_pzd: dict,
) -> dict:
    """One row of ``closed_loop_check`` from the three runs' ``control.metrics.compute_metrics`` dicts."""
    row: dict = {
        "scenario": scenario,
        "law": law_label(law),
        "duration_s": duration_s,
        "settle_s": settle_s,
        "damper": damper_name,
        "passive_exposure_h": passive["exposure_reduced_comfort_h"],
        "passive_acc_k_wk_rms_m_s2": passive["acc_k_wk_rms_m_s2"],
    }
    for run, m in (("model", model), ("sim_pzd", sim_pzd)):
        for key, col in _RUN_FIELDS.items():
            row[f"{run}_{col}"] = m[key]
    row["gap_wk_db"] = gap_db(row["sim_pzd_acc_k_wk_rms_m_s2"], row["model_acc_k_wk_rms_m_s2"])
    row["exposure_ratio"] = _ratio(row["model_exposure_h"], row["sim_pzd_exposure_h"])
    return row


def _fmt(value: float | None, digits: int = 3) -> str:
    return "diverged" if value is None else f"{value:.{digits}g}"


def closed_loop_markdown(rows: list[dict]) -> str:
    """The rows as a Markdown table: exposure (h) / Wk r.m.s. / a_K r.m.s. per run, gap and ratio."""
    lines = [
        "| scenario | passive: exposure (h) | model in the loop: exposure (h), Wk, a_K r.m.s. (m/s²) "
        "| simulated PZD physics, same map: exposure (h), Wk, a_K r.m.s. (m/s²) | gap Wk (dB) | exposure ratio |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = [
            r["scenario"],
            _fmt(r["passive_exposure_h"]),
            *(
                f"{_fmt(r[f'{k}_exposure_h'])}, {_fmt(r[f'{k}_acc_k_wk_rms_m_s2'])}, {_fmt(r[f'{k}_acc_k_rms_m_s2'])}"
                for k in ("model", "sim_pzd")
            ),
            "—" if r["gap_wk_db"] is None else f"{r['gap_wk_db']:+.1f}",
            "—" if r["exposure_ratio"] is None else f"×{r['exposure_ratio']:.3g}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def closed_loop_json(rows: list[dict]) -> dict:
    """JSON-able document of the rows (non-finite values are already None)."""
    return {
        "schema": CHECK_SCHEMA,
        "law": rows[0]["law"] if rows else None,
        "damper": rows[0]["damper"] if rows else None,
        "gap_wk_db_max": max((r["gap_wk_db"] for r in rows if r["gap_wk_db"] is not None), default=None),
        "rows": rows,
    }
