"""Human-readable fit report in the style of lmfit's ``fit_report``."""

from __future__ import annotations

import numpy as np
from pzdrig.identify.fitting import FitResult

CORREL_SHOWN = 0.5


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def _input_lag_line(result: FitResult) -> str:
    lag = result.input_lag
    if lag is None:
        return (f"    input lag tau = {result.model.input_lag_s:g} s (given to the fit; not identified: that needs "
                "tests whose input changes during the motion)")
    return (f"    input lag tau = {1e3 * lag.tau_s:.4g} ms +/- {1e3 * lag.stderr_s:.2g} ms (1 se), 95 % "
            f"[{1e3 * lag.ci95_s[0]:.4g}, {1e3 * lag.ci95_s[1]:.4g}] ms; identified from {len(lag.tests)} "
            f"varying-input test(s): error {lag.cost:.4g} vs {lag.cost_without_lag:.4g} without the lag")


def _rate_limit_line(result: FitResult, unit: str) -> str | None:
    rate = float(getattr(result.model, "input_rate_limit_per_s", 0.0) or 0.0)
    est = next((e for e in result.estimates if e.name == "input_rate_limit_per_s"), None)
    if rate <= 0.0:
        return None
    spread = f" +/- {est.stderr:.3g} (1 se)" if est is not None else " (given to the fit)"
    return f"    input rate limit = {rate:.4g} {unit or 'input units'}/s{spread}"


def fit_report(result: FitResult, input_name: str = "input", input_unit: str = "",
               per_test: list[dict] | None = None, heldout: list[dict] | None = None,
               extra: list[str] | None = None) -> str:
    m = result.model
    lines = ["[[Model]]",
             f"    {m.name}; control input {input_name} [{input_unit}] at levels "
             + ", ".join(f"{u:g}" for u in m.levels),
             "    dependence on the input: " + (", ".join(f"{k}: {v}" for k, v in m.dependence.items()) or "none")
             + ("; fixed: " + ", ".join(f"{k}={v:g}" for k, v in m.fixed.items()) if m.fixed else ""),
             _input_lag_line(result),
             *filter(None, [_rate_limit_line(result, input_unit)]),
             "[[Fit Statistics]]",
             f"    # fitting method   = differential_evolution (seed {result.seed}) + least_squares (trf)",
             f"    # function evals   = {result.nfev} (record simulations)",
             f"    # data points      = {result.n_residuals}",
             f"    # variables        = {result.n_params}",
             f"    chi-square         = {_fmt(result.cost)}  (weighted: residual / (max|F| sqrt(n)) per test)",
             f"    reduced chi-square = {_fmt(result.cost / max(result.n_residuals - result.n_params, 1))}",
             f"    Akaike info crit   = {result.aic:.2f}",
             f"    Bayesian info crit = {result.bic:.2f}",
             f"    residual long-run variance factor = {result.autocorr_factor:.3g} (median per test, AR(p) noise model)",
             f"    fit time           = {result.fit_time_s:.2f} s",
             "[[Variables]]"]
    width = max(len(e.name) for e in result.estimates) if result.estimates else 4
    for e in result.estimates:
        rel = f"({100 * e.stderr / abs(e.value):.2f}%)" if e.value else ""
        flag = "  (at bound)" if e.at_bound else ""
        lines.append(f"    {e.name + ':':<{width + 1}} {e.value:12.6g} +/- {e.stderr:<10.4g} {rel:>10} {e.unit:<6} "
                     f"95% CI [{e.ci95[0]:.5g}, {e.ci95[1]:.5g}]{flag}")
    if result.per_level:
        lines.append("[[Per-level fits]] (constant parameters, each level's tests alone)")
        bases = list(next(iter(result.per_level.values())))
        lines.append("    " + f"{'u':>8} " + " ".join(f"{b:>11}" for b in bases))
        for u, vals in sorted(result.per_level.items()):
            lines.append("    " + f"{u:8.4g} " + " ".join(f"{vals[b]:11.4g}" for b in bases))
    lines.append(f"[[Correlations]] (unreported correlations are < {CORREL_SHOWN:.2f})")
    names = [e.name for e in result.estimates]
    pairs = [(abs(result.correlation[i, j]), i, j) for i in range(len(names)) for j in range(i + 1, len(names))
             if abs(result.correlation[i, j]) >= CORREL_SHOWN]
    for _, i, j in sorted(pairs, reverse=True)[:20]:
        lines.append(f"    C({names[i]}, {names[j]}) = {result.correlation[i, j]:+.4f}")
    lines += result_lines(per_test, heldout, [*result.warnings, *(extra or [])])
    return "\n".join(lines)


def result_lines(per_test: list[dict] | None, heldout: list[dict] | None, warnings: list[str]) -> list[str]:
    """The report's metric sections (fitted, held-out) and its warnings."""
    lines: list[str] = []
    for title, rows in (("[[Metrics: fitted tests]]", per_test), ("[[Metrics: held-out tests]]", heldout)):
        if rows:
            lines.append(title)
            lines.extend("    " + line for line in metric_lines(rows))
    if warnings:
        lines.append("[[Warnings]]")
        lines.extend(f"    {w}" for w in warnings)
    return lines


def _nan_fmt(x: float | None, spec: str) -> str:
    return format(x, spec) if x is not None and np.isfinite(x) else format("-", spec.split(".")[0].rstrip("f+"))


def metric_lines(rows: list[dict]) -> list[str]:
    """Metric table lines: sines (one-cycle RMSE/max|F|, NRMSE, E_t, E_x, E_v, dE/E, R2), then step and
    random records (NRMSE = RMSE/std(F), peak error, error at |v| < 0.05 m/s; t63/t90 measured and
    predicted, ms), each with its mean."""
    lines: list[str] = []
    sines = [r for r in rows if r.get("kind", "sine") == "sine"]
    others = [r for r in rows if r.get("kind", "sine") != "sine"]
    if sines:
        lines.append(f"{'test':<24} {'1-cycle RMSE/max|F|':>19} {'NRMSE':>7} {'E_t':>6} {'E_x':>6} {'E_v':>6} "
                     f"{'dE/E':>7} {'R2':>6}")
        for r in sines:
            lines.append(f"{r['test']:<24} {r['one_cycle_rmse_over_max']:19.4f} {r['nrmse']:7.4f} {r['e_t']:6.3f} "
                         f"{r['e_x']:6.3f} {r['e_v']:6.3f} {r['energy_error']:+7.3f} {r['r2']:6.3f}")
        lines.append(f"{'mean':<24} {np.mean([r['one_cycle_rmse_over_max'] for r in sines]):19.4f} "
                     f"{np.mean([r['nrmse'] for r in sines]):7.4f}")
    if others:
        lines.append(f"{'test':<24} {'kind':<6} {'RMSE/std(F)':>11} {'peak err':>8} {'|v|<0.05':>8} {'R2':>6} "
                     f"{'t63 meas/pred ms':>17} {'t90 meas/pred ms':>17}")
        for r in others:
            t63 = f"{_nan_fmt(r.get('t63_measured_ms'), '7.2f')}/{_nan_fmt(r.get('t63_predicted_ms'), '<7.2f')}"
            t90 = f"{_nan_fmt(r.get('t90_measured_ms'), '7.2f')}/{_nan_fmt(r.get('t90_predicted_ms'), '<7.2f')}"
            lines.append(f"{r['test']:<24} {r['kind']:<6} {r['nrmse_std']:11.4f} {r['peak_error']:8.4f} "
                         f"{_nan_fmt(r['low_velocity_rmse_over_std'], '8.4f')} {r['r2']:6.3f} "
                         f"{t63 if 'steps_scored' in r else '-':>17} {t90 if 'steps_scored' in r else '-':>17}")
        lines.append(f"{'mean':<24} {'':<6} {np.mean([r['nrmse_std'] for r in others]):11.4f} "
                     f"{np.mean([r['peak_error'] for r in others]):8.4f}")
    return lines
