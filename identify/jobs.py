"""The identification job that the service (and the CLI) runs: load, check, preprocess, fit, validate,
plot and export. ``run_identification(...) -> IdentificationResult``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from pzdrig.identify.closed_loop_section import closed_loop_section, section_lines
from pzdrig.identify.dataset import Dataset, load_sources
from pzdrig.identify.export import build_export
from pzdrig.identify.fitting import FitResult, fit
from pzdrig.identify.jobs_pzd import (
    PZD_MODEL,
    PzdFit,
    check_pzd_input,
    fit_pzd_tests,
    pzd_export,
    pzd_input_source,
    pzd_report,
)
from pzdrig.identify.models import MODEL_NAMES
from pzdrig.identify.plots import c_eq_png, loops_png
from pzdrig.identify.prepare_records import prepare_record
from pzdrig.identify.preprocess import PreparedTest, input_span
from pzdrig.identify.report import fit_report, result_lines
from pzdrig.identify.summary import level_summaries
from pzdrig.identify.validation import (
    compare_models,
    default_holdout,
    evaluate,
    heldout_score,
    predict,
    split,
)

MODEL_CHOICES = (*MODEL_NAMES, PZD_MODEL, "auto")
"""``auto`` ranks MODEL_NAMES only: ``pzd`` (own fit, commanded volts of a PZD only) is chosen by name."""


@dataclass
class IdentificationResult:
    """Everything one identification produced. ``to_dict()`` is JSON-able (plots listed by name)."""

    model_name: str
    fit: FitResult | PzdFit
    per_test: list[dict]
    mean_metrics: dict
    heldout: dict | None
    comparison: list[dict]
    summaries: list[dict]
    controller_export: dict
    plots: dict[str, bytes] = field(default_factory=dict)
    report_text: str = ""
    warnings: list[str] = field(default_factory=list)
    tests: list[PreparedTest] = field(default_factory=list, repr=False)
    closed_loop: dict | None = None

    def to_dict(self) -> dict:
        return {"model": self.model_name, "fit": self.fit.to_dict(), "per_test": self.per_test,
                "mean_metrics": self.mean_metrics, "heldout": self.heldout, "comparison": self.comparison,
                "summaries": self.summaries, "controller_export": self.controller_export,
                "plots": sorted(self.plots), "warnings": self.warnings, "report_text": self.report_text,
                "closed_loop": self.closed_loop}


def prepare_dataset(dataset: Dataset) -> list[PreparedTest]:
    """Prepare every test by its kind (``identify.prepare_records``); a test whose input changes within it
    (by > 10 % of the levels' span) is marked ``input_varies`` (it identifies the input dynamics)."""
    span = input_span([record.level for record in dataset.tests])
    return [prepare_record(record, input_span=span) for record in dataset.tests]


def cycle_tests(tests: list[PreparedTest]) -> list[PreparedTest]:
    """The constant-input sines (c_eq table, summaries), else every test."""
    return [t for t in tests if t.kind == "sine" and not t.input_varies] or tests


def run_identification(sources: list[str | Path], model: str, data_dir: Path | None = None, seed: int = 0,
                       progress: Callable[[float, str], None] | None = None,
                       holdout: tuple[str, float] | None = None, make_plots: bool = True,
                       input_source: str | None = None, closed_loop: bool = True,
                       closed_loop_duration_s: float | None = None, **fit_kwargs) -> IdentificationResult:
    """Identify ``model`` (one of MODEL_CHOICES) from manifests / run dirs / run ids.

    ``holdout=("frequency", 0.25)`` fits without those tests and scores them; ``model="auto"`` fits every
    model, ranks them by held-out error (default held-out group: the median frequency) and keeps the best.
    ``input_source``: which per-sample input to fit on (measured, commanded, both; None: measured where
    recorded, see ``identify.run_inputs``; ``pzd``: commanded only, ``identify.jobs_pzd``).
    ``closed_loop``: add the closed-loop check of the export (``identify.closed_loop_section``; where it
    applies, a voltage export in the PZD's range), each scenario shortened to ``closed_loop_duration_s``.
    Raises DataError for bad input, ValueError for a bad model name, input or hold-out.
    """
    if model not in MODEL_CHOICES:
        raise ValueError(f"model '{model}' is not one of {MODEL_CHOICES}")
    sink = progress or (lambda _f, _m: None)
    done = [0.0]

    def report(fraction: float, message: str) -> None:  # monotone, in [0, 1]
        done[0] = min(1.0, max(done[0], fraction))
        sink(done[0], message)

    if model == PZD_MODEL:
        input_source = pzd_input_source(input_source)
    report(0.0, "loading data")
    dataset = load_sources([str(s) for s in sources], data_dir, input_source)
    if model == PZD_MODEL:
        check_pzd_input(dataset.input_name, dataset.input_unit)
    tests = prepare_dataset(dataset)
    warnings = [w for r in dataset.tests for w in r.provenance.get("warnings", [])]
    warnings += [w for t in tests for w in t.warnings]
    report(0.05, f"{len(tests)} tests prepared")
    comparison: list[dict] = []
    if model == "auto":
        hold = holdout or default_holdout(tests)
        ranked = compare_models(tests, seed=seed, holdout=hold,
                                progress=lambda f, m: report(0.05 + 0.6 * f, m), **fit_kwargs)
        comparison = [{"model": c.model, "aic": c.fit.aic, "bic": c.fit.bic, "n_params": c.fit.n_params,
                       "fit_time_s": c.fit.fit_time_s, "train": c.train_mean, "heldout": c.heldout_mean,
                       "heldout_group": list(hold) if hold else None} for c in ranked]
        chosen = ranked[0].model
        holdout = hold
        warnings.append(f"auto: chose '{chosen}' by " + ("held-out one-cycle error" if hold else "BIC"))
        scale = 0.3
    else:
        chosen, scale = model, 0.9
    train, held = split(tests, *holdout) if holdout else (tests, [])
    fit_progress = lambda f, m: report(0.95 - scale + scale * f, m)  # noqa: E731
    if chosen == PZD_MODEL:
        result, damper = fit_pzd_tests(train, fit_progress, **fit_kwargs)
    else:
        result = fit(chosen, train, seed=seed, progress=fit_progress, **fit_kwargs)
        damper = result.model
    per_test, mean = evaluate(damper, train)
    heldout = None
    if held:
        held_rows, held_mean = evaluate(damper, held)
        heldout = {"by": holdout[0], "value": holdout[1], "per_test": held_rows, "mean": held_mean}
    report(0.96, "building the controller export")
    metrics = {"fitted_mean": mean, "heldout_mean": heldout["mean"] if heldout else None}
    if chosen == PZD_MODEL:
        export = pzd_export(result, train, dataset.provenance, metrics, seed)
    else:
        export = build_export(result.model, result.to_dict(), cycle_tests(train), dataset.input_name,
                              dataset.input_unit, dataset.provenance, metrics=metrics,
                              heldout_tests=[t for t in held if t.kind == "sine"], input_lag=result.input_lag)
    report(0.97, "closed-loop check" if closed_loop else "closed-loop check skipped")
    loop = closed_loop_section(export, closed_loop, closed_loop_duration_s)
    plots: dict[str, bytes] = {}
    if make_plots:
        report(0.98, "plotting")
        predicted = predict(damper, train + held)
        held_names = {t.name for t in held}
        plots["loops_force_displacement.png"] = loops_png(train + held, predicted,
                                                          f"{chosen}: measured (black) vs predicted (red)",
                                                          held_out=held_names)
        plots["loops_force_velocity.png"] = loops_png(train + held, predicted, f"{chosen}: force-velocity",
                                                      kind="fv", held_out=held_names)
        if chosen != PZD_MODEL:  # pzd's c_eq table is the model's map only (no measured c_eq per test)
            plots["c_eq.png"] = c_eq_png(export["c_eq_table"], f"{dataset.input_name} [{dataset.input_unit}]")
    held_rows = heldout["per_test"] if heldout else None
    if chosen == PZD_MODEL:
        text = "\n".join(pzd_report(result) + result_lines(per_test, held_rows, [*result.warnings, *warnings]))
    else:
        text = fit_report(result, dataset.input_name, dataset.input_unit, per_test, held_rows, extra=warnings)
    text += "\n" + "\n".join(section_lines(loop))
    if comparison:
        text += "\n[[Model comparison]] (ranked by held-out one-cycle RMSE/max|F| of sines, else RMSE/std(F))\n"
        for c in comparison:
            held_txt = f"{heldout_score(c['heldout']):.4f}" if c["heldout"] else "-"
            text += (f"    {c['model']:<9} params={c['n_params']:<3} AIC={c['aic']:.1f} BIC={c['bic']:.1f} "
                     f"train={heldout_score(c['train']):.4f} held-out={held_txt}\n")
    report(1.0, "done")
    return IdentificationResult(chosen, result, per_test, mean, heldout, comparison,
                                level_summaries([t for t in tests if t.kind == "sine" and not t.input_varies]),
                                export, plots, text, warnings, tests, loop)
