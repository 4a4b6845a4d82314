"""Ride-comfort and wheel-force metrics of a simulated run (SI; field names carry the unit)."""

from __future__ import annotations

import numpy as np
from pzdrig.control import iso2631
from pzdrig.control.simulate import SimResult


def wheel_force_indicator(result: SimResult, settle_s: float = 0.0) -> float:
    """W: r.m.s. over time of sqrt(Σ (T_i + S_i)^2) / Q_st (dimensionless).

    The paper's eq. (16) was not available to us; this is the time r.m.s. of the instantaneous
    quantity its wheel-force law minimises, T_i + S_i being the dynamic leg (= wheel) load of the
    plate model and Q_st the mean static leg load m g / 2.
    """
    i0 = int(round(settle_s * result.fs_hz))
    dyn = result.spring_force_n[i0:] + result.damper_force_n[i0:]
    q_st = float(result.params.static_wheel_load_n.mean())
    return float(np.sqrt(np.mean(np.sum(dyn**2, axis=1))) / q_st)


#: A run whose leg travel or a_K exceeds these is reported as diverged (``stable`` False).
DIVERGED_TRAVEL_M = 0.5
DIVERGED_ACC_M_S2 = 100.0


def is_stable(result: SimResult) -> bool:
    """False when the run diverged: non-finite values, |travel| > 0.5 m or |a_K| > 100 m/s^2."""
    a, x = result.acc_k_m_s2, result.travel_m
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(x))):
        return False
    return bool(np.abs(x).max() <= DIVERGED_TRAVEL_M and np.abs(a).max() <= DIVERGED_ACC_M_S2)


def validity_check(result: SimResult, validity: dict | None, settle_s: float = 0.0) -> dict:
    """How far the run leaves an identified model's validity ranges (fractions of samples, 0..1)."""
    if not validity:
        return {"checked": False, "warnings": ["the model export states no validity ranges"]}
    i0 = int(round(settle_s * result.fs_hz))
    v = np.abs(result.rel_velocity_m_s[i0:])
    travel = result.travel_m[i0:]
    x = np.abs(travel - travel.mean(axis=0))  # dynamic travel; the static offset sits on the springs
    out: dict = {"checked": True, "validity": validity, "warnings": []}
    if "velocity_m_s" in validity:
        v_max = float(max(abs(b) for b in validity["velocity_m_s"]))
        out["velocity_outside_fraction"] = float((v > v_max).mean())
        out["velocity_peak_m_s"] = float(v.max())
        if out["velocity_outside_fraction"] > 0.0:
            out["warnings"].append(
                f"leg velocity exceeds the model's validated |v| <= {v_max:.3g} m/s for "
                f"{100 * out['velocity_outside_fraction']:.1f} % of the time (peak {v.max():.3g} m/s)"
            )
    if "amplitude_m" in validity:
        x_max = float(max(validity["amplitude_m"]))
        out["travel_outside_fraction"] = float((x > x_max).mean())
        if out["travel_outside_fraction"] > 0.0:
            out["warnings"].append(
                f"dynamic leg travel exceeds the model's validated amplitude {x_max:.3g} m for "
                f"{100 * out['travel_outside_fraction']:.1f} % of the time"
            )
    if "frequency_hz" in validity:
        lo, hi = (float(b) for b in validity["frequency_hz"])
        out["frequency_hz_validated"] = [lo, hi]
        if hi - lo < 1.0:
            out["warnings"].append(
                f"the model was identified at {lo:.3g}..{hi:.3g} Hz only; the closed loop excites a broader band"
            )
    return out


def compute_metrics(result: SimResult, settle_s: float = 0.0) -> dict:
    """All metrics of one run over t >= settle_s (the weighting filters run over the whole record).

    Values that are not finite (a diverged run, ``stable`` False) are reported as None.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        return _finite_or_none(_metrics(result, settle_s))


def _finite_or_none(value):
    """Non-finite numbers (a diverged run) become None, so the report stays strict JSON."""
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _metrics(result: SimResult, settle_s: float) -> dict:
    fs = result.fs_hz
    i0 = int(round(settle_s * fs))
    a = result.acc_k_m_s2
    a_s = a[i0:]
    aw85 = iso2631.weighted_rms_1985(a_s, fs)
    travel = result.travel_m[i0:]
    dyn = result.spring_force_n[i0:] + result.damper_force_n[i0:]
    q = result.params.static_wheel_load_n
    return {
        "acc_k_rms_m_s2": float(np.sqrt(np.mean(a_s**2))),
        "acc_k_peak_m_s2": float(np.abs(a_s).max()),
        "acc_k_wk_rms_m_s2": iso2631.weighted_rms(a, fs, "Wk", settle_s=settle_s),
        "vdv_wk_m_s1_75": iso2631.vdv(a, fs, "Wk", settle_s=settle_s),
        "acc_k_w1985_rms_m_s2": aw85,
        "exposure_reduced_comfort_h": iso2631.reduced_comfort_exposure_h(aw85) if np.isfinite(aw85) else None,
        "wheel_force_indicator_w": wheel_force_indicator(result, settle_s),
        "wheel_load_rms_over_static": (np.sqrt(np.mean(dyn**2, axis=0)) / q).tolist(),
        "travel_rms_m": np.sqrt(np.mean(travel**2, axis=0)).tolist(),
        "travel_peak_m": np.abs(travel).max(axis=0).tolist(),
        "damping_mean_n_s_m": result.damping_cmd_n_s_m[i0:].mean(axis=0).tolist(),
        "duration_s": float(result.time_s[-1] - result.time_s[i0]),
        "stable": is_stable(result),
    }
