"""Prediction, held-out validation, cross-validation (leave a whole amplitude or frequency out) and
model comparison (AIC/BIC on the fitting data, error on held-out tests)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pzdrig.identify.fitting import FitResult, fit
from pzdrig.identify.metrics import mean_metrics, metrics_for_test
from pzdrig.identify.models import MODEL_NAMES, DamperModel
from pzdrig.identify.preprocess import PreparedTest


def predict(model: DamperModel, tests: list[PreparedTest]) -> list[np.ndarray]:
    """Predicted force of every test over its whole record (fresh state at the first sample)."""
    return [model.simulate(t.time_s, t.displacement_m, t.velocity_m_s, t.input_u) for t in tests]


def evaluate(model: DamperModel, tests: list[PreparedTest]) -> tuple[list[dict], dict]:
    """Per-test metrics (with the test name) and their means."""
    per_test = []
    for t, f in zip(tests, predict(model, tests), strict=True):
        per_test.append({"test": t.name, **metrics_for_test(t, f)})
    return per_test, mean_metrics(per_test)


CV_GROUPINGS = ("frequency", "amplitude", "test")


def group_key(test: PreparedTest, by: str) -> float | str:
    """The held-out group of a test: its nominal amplitude (mm), nominal frequency (Hz) or its name
    (``test``: leave one test out)."""
    if by == "amplitude":
        return round((test.nominal_amplitude_m or test.amplitude_m) * 1e3, 3)
    if by == "frequency":
        return round(test.nominal_frequency_hz or test.frequency_hz, 4)
    if by == "test":
        return test.name
    raise ValueError(f"group by '{by}' is not one of {CV_GROUPINGS}")


def format_group(value: float | str) -> str:
    return value if isinstance(value, str) else f"{value:g}"


def _same_group(key: float | str, value: float | str) -> bool:
    if isinstance(key, str) or isinstance(value, str):
        return key == value
    return bool(np.isclose(key, value))


def split(tests: list[PreparedTest], by: str, value: float | str) -> tuple[list[PreparedTest], list[PreparedTest]]:
    """(training, held-out): the held-out tests are those whose group equals ``value``."""
    held = [t for t in tests if _same_group(group_key(t, by), value)]
    if not held:
        raise ValueError(f"no test has {by} {format_group(value)} "
                         f"(groups: {sorted({group_key(t, by) for t in tests})})")
    return [t for t in tests if t not in held], held


def default_holdout(tests: list[PreparedTest]) -> tuple[str, float] | None:
    """A held-out group that leaves every level in training: the median frequency group (interpolation)."""
    for by in ("frequency", "amplitude"):
        groups = sorted({group_key(t, by) for t in tests})
        if len(groups) >= 3:
            return by, groups[len(groups) // 2]
    return None


@dataclass
class FoldResult:
    by: str
    held_out: float | str  # the group value: amplitude (mm), frequency (Hz) or test name
    train_tests: list[str]
    per_test: list[dict]
    mean: dict
    fit_time_s: float


def cross_validate(model_name: str, tests: list[PreparedTest], by: str, seed: int = 0,
                   progress: Callable[[float, str], None] | None = None, **fit_kwargs) -> list[FoldResult]:
    """Leave one whole amplitude or frequency group (or, ``by="test"``, one test) out at a time; fit on
    the rest, score the held-out tests. Folds that would leave an input level untrained are skipped."""
    groups = sorted({group_key(t, by) for t in tests}) if by != "test" else [t.name for t in tests]
    folds = []
    for i, g in enumerate(groups):
        train, held = split(tests, by, g)
        if not train or {t.level for t in held} - {t.level for t in train}:
            continue  # a level would be untrained: not a valid fold for input-dependent parameters
        if progress:
            progress(i / len(groups), f"cross-validation: {by} {format_group(g)} held out")
        result = fit(model_name, train, seed=seed, **fit_kwargs)
        per_test, mean = evaluate(result.model, held)
        folds.append(FoldResult(by, g, [t.name for t in train], per_test, mean, result.fit_time_s))
    return folds


def heldout_score(mean: dict) -> float:
    """The score models are ranked by: the one-cycle RMSE/max|F| of the sines, else RMSE/std(F)."""
    return float(mean.get("one_cycle_rmse_over_max", mean.get("nrmse_std", np.inf)))


@dataclass
class Comparison:
    model: str
    fit: FitResult
    train_mean: dict
    heldout_mean: dict | None


def compare_models(tests: list[PreparedTest], seed: int = 0, models: tuple[str, ...] = MODEL_NAMES,
                   holdout: tuple[str, float] | None = None,
                   progress: Callable[[float, str], None] | None = None, **fit_kwargs) -> list[Comparison]:
    """Fit every model on the training tests; rank by held-out one-cycle error (else by BIC)."""
    train, held = (split(tests, *holdout) if holdout else (tests, []))
    out = []
    for i, name in enumerate(models):
        if progress:
            progress(i / len(models), f"auto: fitting {name}")
        result = fit(name, train, seed=seed, **fit_kwargs)
        _, train_mean = evaluate(result.model, train)
        held_mean = evaluate(result.model, held)[1] if held else None
        out.append(Comparison(name, result, train_mean, held_mean))
    out.sort(key=lambda c: heldout_score(c.heldout_mean) if c.heldout_mean else c.fit.bic)
    return out
