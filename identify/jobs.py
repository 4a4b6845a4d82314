"""The identification job that the service (and the CLI) runs: load, check, preprocess, fit, validate,
plot and export. ``run_identification(...) -> IdentificationResult``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from pzdrig.identify.dataset import Dataset, load_sources
from pzdrig.identify.export import build_export
from pzdrig.identify.fitting import FitResult, fit
from pzdrig.identify.models import MODEL_NAMES
from pzdrig.identify.plots import c_eq_png, loops_png
from pzdrig.identify.prepare_records import prepare_record
from pzdrig.identify.preprocess import PreparedTest, input_span
from pzdrig.identify.report import fit_report
from pzdrig.identify.summary import level_summaries
from pzdrig.identify.validation import (
    compare_models,
    default_holdout,
    evaluate,
    heldout_score,
    predict,
    split,
)

MODEL_CHOICES = (*MODEL_NAMES, "auto")


@dataclass
class IdentificationResult:
    """Everything one identification produced. ``to_dict()`` is JSON-able (plots listed by name)."""

    model_name: str
    fit: FitResult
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

    def to_dict(self) -> dict:
        return {"model": self.model_name, "fit": self.fit.to_dict(), "per_test": self.per_test,
                "mean_metrics": self.mean_metrics, "heldout": self.heldout, "comparison": self.comparison,
                "summaries": self.summaries, "controller_export": self.controller_export,
                "plots": sorted(self.plots), "warnings": self.warnings, "report_text": self.report_text}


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
                       input_source: str | None = None, **fit_kwargs) -> IdentificationResult:
    """Identify ``model`` (one of MODEL_CHOICES) from manifests / run dirs / run ids.

    ``holdout=("frequency", 0.25)`` fits without those tests and scores them; ``model="auto"`` fits every
    model, ranks them by held-out error (default held-out group: the median frequency) and keeps the best.
    ``input_source``: which per-sample input to fit on (measured, commanded, both; None: measured where
    recorded, see ``identify.run_inputs``). Raises DataError for bad input, ValueError for a bad model
    name or hold-out.
    """
    if model not in MODEL_CHOICES:
        raise ValueError(f"model '{model}' is not one of {MODEL_CHOICES}")
    sink = progress or (lambda _f, _m: None)
    done = [0.0]

    def report(fraction: float, message: str) -> None:  # monotone, in [0, 1]
        done[0] = min(1.0, max(done[0], fraction))
        sink(done[0], message)

    report(0.0, "loading data")
    dataset = load_sources([str(s) for s in sources], data_dir, input_source)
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
    result = fit(chosen, train, seed=seed, progress=lambda f, m: report(0.95 - scale + scale * f, m), **fit_kwargs)
    per_test, mean = evaluate(result.model, train)
    heldout = None
    if held:
        held_rows, held_mean = evaluate(result.model, held)
        heldout = {"by": holdout[0], "value": holdout[1], "per_test": held_rows, "mean": held_mean}
    report(0.96, "building the controller export")
    export = build_export(result.model, result.to_dict(), cycle_tests(train), dataset.input_name, dataset.input_unit,
                          dataset.provenance, metrics={"fitted_mean": mean,
                                                       "heldout_mean": heldout["mean"] if heldout else None},
                          heldout_tests=[t for t in held if t.kind == "sine"], input_lag=result.input_lag)
    plots: dict[str, bytes] = {}
    if make_plots:
        report(0.98, "plotting")
        predicted = predict(result.model, train + held)
        held_names = {t.name for t in held}
        plots["loops_force_displacement.png"] = loops_png(train + held, predicted,
                                                          f"{chosen}: measured (black) vs predicted (red)",
                                                          held_out=held_names)
        plots["loops_force_velocity.png"] = loops_png(train + held, predicted, f"{chosen}: force-velocity",
                                                      kind="fv", held_out=held_names)
        plots["c_eq.png"] = c_eq_png(export["c_eq_table"], f"{dataset.input_name} [{dataset.input_unit}]")
    text = fit_report(result, dataset.input_name, dataset.input_unit, per_test,
                      heldout["per_test"] if heldout else None, extra=warnings)
    if comparison:
        text += "\n[[Model comparison]] (ranked by held-out one-cycle RMSE/max|F| of sines, else RMSE/std(F))\n"
        for c in comparison:
            held_txt = f"{heldout_score(c['heldout']):.4f}" if c["heldout"] else "-"
            text += (f"    {c['model']:<9} params={c['n_params']:<3} AIC={c['aic']:.1f} BIC={c['bic']:.1f} "
                     f"train={heldout_score(c['train']):.4f} held-out={held_txt}\n")
    report(1.0, "done")
    return IdentificationResult(chosen, result, per_test, mean, heldout, comparison,
                                level_summaries([t for t in tests if t.kind == "sine" and not t.input_varies]),
                                export, plots, text, warnings, tests)
