"""The grey-box PZD model ``pzd`` in the identification job (``identify.jobs.run_identification``), the CLI
and ``pzdrig predict``: its own fit (``identify.model_pzd.fit_pzd``) on the prepared records of any kind,
its export (``identify.export_pzd.export_document``) and the same metrics as the other models.

Input: the kernel's first stage is the amplifier (command -> output voltage, lag and slew), so it is fed
the commanded voltage (``voltage_command_v`` of a run, a manifest's ``input_command`` column). Without
``--input`` the job takes the commanded input; ``measured`` (the amplifier's output, ``stack_voltage_v``)
and ``both`` are refused (``pzd_input_source``): the amplifier would be modelled twice. The input must be
a voltage (V). ``auto`` does not consider ``pzd`` (``identify.jobs``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pzdrig.identify import kernels
from pzdrig.identify.export_pzd import export_document, validity_from_records
from pzdrig.identify.kernel_pzd import PZD_DECL
from pzdrig.identify.model_pzd import PZD_PARAMS, PzdModel, fit_pzd
from pzdrig.identify.preprocess import PreparedTest

PZD_MODEL = PZD_DECL.name
SKIP_S = 0.0
"""Seconds at the start of each record left out of the cost. 0: on ``rig.sim.records`` 3 s records the fit
from the prepared records stops after 27 evaluations (17 s); with 0.2 s left out it ran 400 evaluations
(250 s) to a 3x higher cost (the records' first samples, from rest, pin the force offset and the state)."""
FIT_OPTIONS = ("max_nfev", "skip_s", "start", "fixed")


def pzd_input_source(input_source: str | None) -> str:
    """The input the pzd fit reads: ``commanded`` (also for None); ValueError for measured / both."""
    if input_source in (None, "commanded"):
        return "commanded"
    raise ValueError(f"model '{PZD_MODEL}' is fed the commanded voltage (its amplifier stage, command -> stack "
                     f"voltage, is in the model): --input {input_source} is not supported; use --input commanded "
                     "(the default for pzd; a manifest's input_command column, a run's voltage_command_v)")


def check_pzd_input(input_name: str, input_unit: str) -> None:
    """ValueError unless the data's input is a voltage (V)."""
    if input_unit.strip().lower() != "v":
        raise ValueError(f"model '{PZD_MODEL}' needs the PZD's voltage command in V; the data's input is "
                         f"'{input_name}' in '{input_unit}'")


@dataclass
class PzdDamper:
    """A kernel coefficient vector with ``DamperModel.simulate``'s call (for metrics, plots, predict)."""

    coeffs: np.ndarray
    name: str = PZD_MODEL

    @classmethod
    def from_export(cls, doc: dict) -> PzdDamper:
        return cls(np.ascontiguousarray(doc["model"]["coeffs"], dtype=np.float64), doc["model"]["name"])

    def simulate(self, time_s: np.ndarray, displacement_m: np.ndarray, velocity_m_s: np.ndarray,
                 input_u: np.ndarray) -> np.ndarray:
        """Force (N) per sample from a fresh state at the first sample (virgin stack, 0 V)."""
        out = np.empty(len(time_s))
        kernels.simulate_records(self.coeffs, *(np.ascontiguousarray(a, dtype=np.float64) for a in
                                                (time_s, displacement_m, velocity_m_s, input_u)),
                                 np.array([0, len(time_s)], dtype=np.int64), out)
        return out


@dataclass
class PzdFit:
    """The pzd fit as ``IdentificationResult.fit`` (``to_dict`` JSON-able, ``fit_time_s``)."""

    model: PzdModel
    tests: list[str]
    warnings: list[str] = field(default_factory=list)

    @property
    def fit_time_s(self) -> float:
        return float(self.model.fit_info.get("fit_time_s", 0.0))

    def to_dict(self) -> dict:
        info = self.model.fit_info
        units = {s.name: s.unit for s in PZD_PARAMS}
        return {"model": {"name": PZD_MODEL, "values": dict(self.model.values)},
                "parameters": [{"name": k, "unit": units[k], "value": float(v), "fixed": k in info.get("fixed", {})}
                               for k, v in self.model.values.items()],
                "cost": info.get("cost"), "nfev": info.get("nfev"), "message": info.get("message"),
                "fit_time_s": self.fit_time_s, "fit_cpu_s": info.get("fit_cpu_s"), "samples": info.get("samples"),
                "tests": self.tests, "warnings": self.warnings, "input_lag": None}


def fit_pzd_tests(train: list[PreparedTest], progress: Callable[[float, str], None],
                  **options) -> tuple[PzdFit, PzdDamper]:
    """``fit_pzd`` on the prepared training records (``options``: FIT_OPTIONS; ``input_lag_s`` None only)."""
    lag = options.pop("input_lag_s", None)
    if lag is not None:
        raise ValueError(f"model '{PZD_MODEL}' has its input dynamics (amplifier, stack lag) in the model: "
                         "--input-lag-s does not apply")
    unknown = sorted(set(options) - set(FIT_OPTIONS))
    if unknown:
        raise ValueError(f"model '{PZD_MODEL}': fit option(s) {unknown} not one of {FIT_OPTIONS}")
    options.setdefault("skip_s", SKIP_S)
    progress(0.1, f"fitting pzd on {len(train)} records ({sum(len(t.time_s) for t in train)} samples)")
    model = fit_pzd(train, **options)
    fit = PzdFit(model, [t.name for t in train])
    if model.fit_info.get("status", 1) <= 0:
        fit.warnings.append(f"pzd fit: {model.fit_info.get('message')}")
    progress(1.0, f"pzd fitted in {fit.fit_time_s:.1f} s ({model.fit_info.get('nfev')} evaluations)")
    return fit, PzdDamper(model.coeffs())


def pzd_export(fit: PzdFit, train: list[PreparedTest], sources: list[dict], metrics: dict, seed: int) -> dict:
    """export_pzd's document with the records' validity, the input range, metrics and provenance."""
    from pzdrig import __version__

    doc = export_document(fit.model, validity=validity_from_records(train), metrics=metrics)
    lo, hi = doc["validity"]["input"]
    doc["input"].update({"min": lo, "max": hi})
    doc["warnings"] = list(fit.warnings)
    doc["provenance"].update({"pzdrig_version": __version__, "sources": sources, "seed": seed})
    return doc


def pzd_report(fit: PzdFit, n_params_free: int | None = None) -> list[str]:
    """The report's model, fit and variables sections."""
    info = fit.model.fit_info
    units = {s.name: s.unit for s in PZD_PARAMS}
    fixed = info.get("fixed", {})
    lines = ["[[Model]]",
             f"    {PZD_MODEL}: grey-box PZD chain (amplifier -> stack -> valve gap -> gap flow -> chambers), "
             "fed the commanded voltage [V]; input dynamics inside the model (no separate lag)",
             "[[Fit Statistics]]",
             "    # fitting method   = least_squares (trf, bounded, log scaling where declared)",
             f"    # function evals   = {info.get('nfev')} (record simulations, plus the Jacobian's)",
             f"    # data points      = {info.get('samples')}",
             f"    # variables        = {n_params_free or len(info.get('free', []))}",
             f"    cost               = {info.get('cost', float('nan')):.6g}  (0.5 sum of squares of residual / "
             "(std F sqrt(n)) per record)",
             f"    fit time           = {fit.fit_time_s:.2f} s ({info.get('fit_cpu_s', float('nan')):.2f} s CPU); "
             f"{info.get('message')}",
             "[[Variables]]"]
    width = max(len(k) for k in fit.model.values)
    for k, v in fit.model.values.items():
        lines.append(f"    {k + ':':<{width + 1}} {v:12.6g} {units[k]:<10}{'  (fixed)' if k in fixed else ''}")
    return lines
