"""Grey-box PZD identification on the simulated PZD: fit time, held-out force error, step rise times,
identified values against the simulator's (a check of the identification only: the fit starts from
generic, data-scaled values).

Records: ``rig.sim.records.identification_records`` (sensor noise on), held-out random records with a
1 ms and a 10 ms mean dwell of the command; t63/t90 of the force after -20 -> 150 V and 150 -> -20 V
steps at constant velocity (triangle, 20 mm) at 0.02, 0.05 and 0.15 m/s, model vs the simulator's
noise-free force.

Usage: python bench/identify_pzd.py [--export MODEL.json] [--duration S]; the last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from pzdrig.identify.export_pzd import export_document, validity_from_records
from pzdrig.identify.model_pzd import PARAM_NAMES, fit_pzd, nrmse
from pzdrig.identify.step_times import force_step_times
from pzdrig.rig.sim import records as rec

STEP_VELOCITIES_M_S = (0.02, 0.05, 0.15)


def simulator_values() -> dict[str, float]:
    """The simulator's parameters in the model's effective units (for the comparison only)."""
    from pzdrig.rig.sim.amplifier_model import AmplifierParams
    from pzdrig.rig.sim.damper import P_ATM_PA, DamperParams
    from pzdrig.rig.sim.piezo import PiezoParams

    d, pz, am = DamperParams(), PiezoParams(), AmplifierParams()
    a1, ar = d.cap_area_m2, d.rod_area_m2
    a2 = a1 - ar
    v10 = a1 * d.stroke_m / 2 + d.chamber_dead_volume_m3
    v20 = a2 * d.stroke_m / 2 + d.chamber_dead_volume_m3
    w, h0 = d.valve_gap_width_m, d.valve_gap_open_m
    return {
        "amp_tau_s": am.small_signal_time_constant_s,
        "amp_rate_v_s": min(am.default_slew_v_per_s, am.current_limit_a / pz.capacitance_f),
        "stack_tau_s": pz.lag_time_constant_s, "hyst_alpha": pz.bouc_wen_alpha,
        "hyst_beta_per_v": pz.bouc_wen_beta_per_v, "hyst_gamma_per_v": pz.bouc_wen_gamma_per_v,
        "gap_kappa_per_v": pz.strain_coefficient_m_per_v / h0, "gap_min": d.valve_gap_stop_m / h0,
        "c_lam_n_s_m": a1**2 * 12 * d.viscosity_ref_pa_s * d.valve_gap_length_m / (w * h0**3),
        "c_turb_n_s2_m2": a1**3 * d.oil_density_kg_m3 / (2 * (d.discharge_coefficient * w * h0) ** 2),
        "k1_n_m": d.bulk_modulus_pa * a1**2 / v10, "k2_n_m": d.bulk_modulus_pa * a1**2 / v20,
        "l1_m": v10 / a1, "l2_m": v20 / a2, "area_ratio": a2 / a1,
        "acc_g_m_s_n": d.accumulator_port_conductance_m3_s_pa / a1**2,
        "acc_k_n_m": d.accumulator_polytropic_index * d.accumulator_precharge_pa * a1**2 / d.accumulator_gas_volume_m3,
        "shuttle_n": d.shuttle_switch_pressure_pa * a1, "f0_n": (P_ATM_PA - d.accumulator_precharge_pa) * ar,
        "fc_n": d.seal_coulomb_friction_n, "vs_m_s": d.seal_stribeck_velocity_m_s,
        "bv_n_s_m": d.seal_viscous_friction_n_s_m,
    }


def step_times_rows(model, velocities=STEP_VELOCITIES_M_S) -> list[dict]:
    """t63/t90 (ms) of the simulator's noise-free force and of the model's, per velocity and direction."""
    rows = []
    for vel in velocities:
        x, u, (k_up, k_down) = rec.step_voltage_on_triangle(0.02, vel, -20.0, 150.0)
        truth = rec.simulate_record(f"steps {vel}", x, u)
        pred = model.simulate([truth])[0]
        stroke_s = 0.02 / vel  # constant-velocity time from the zero crossing to the turn
        for name, k in (("-20->150 V", k_up), ("150->-20 V", k_down)):
            t_step = truth.time_s[k] - 1e-3  # the command changes over the tick ending at sample k
            a = force_step_times(truth.time_s, truth.force_n, t_step, t_step + stroke_s)
            b = force_step_times(truth.time_s, pred, t_step, t_step + stroke_s)
            rows.append({"velocity_m_s": vel, "step": name, "sim_t63_ms": 1e3 * a["t63_s"],
                         "model_t63_ms": 1e3 * b["t63_s"], "sim_t90_ms": 1e3 * a["t90_s"],
                         "model_t90_ms": 1e3 * b["t90_s"], "sim_force_change_n": a["force_after_n"] - a["force_before_n"],
                         "model_force_change_n": b["force_after_n"] - b["force_before_n"]})
    return rows


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--export", default=None, help="write the controller export here")
    ap.add_argument("--duration", type=float, default=8.0, help="random training records' length (s)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    train = rec.identification_records(args.duration, seed=0, noise=True)
    t_records = time.perf_counter() - t0
    model = fit_pzd(train)
    print(f"records {t_records:.1f} s ({sum(len(r) for r in train)} samples), fit {model.fit_info['fit_time_s']:.1f} s wall, "
          f"{model.fit_info['fit_cpu_s']:.1f} s CPU"
          f" ({model.fit_info['nfev']} evaluations)")
    held = {}
    for dwell in (0.001, 0.01):
        noisy = rec.held_out_record(10.0, 99, True, dwell)
        clean = rec.held_out_record(10.0, 99, False, dwell)
        pred = model.simulate([noisy])[0]
        held[f"dwell_{dwell * 1e3:g}ms"] = {"nrmse_vs_measured": nrmse(pred, noisy.force_n),
                                            "nrmse_vs_noise_free": nrmse(pred, clean.force_n),
                                            "force_std_n": float(np.std(clean.force_n))}
        print(f"held-out dwell {dwell * 1e3:g} ms: NRMSE {held[f'dwell_{dwell * 1e3:g}ms']['nrmse_vs_measured']:.4f} "
              f"(vs noise-free {held[f'dwell_{dwell * 1e3:g}ms']['nrmse_vs_noise_free']:.4f})")
    steps = step_times_rows(model)
    for r in steps:
        print(f"  {r['velocity_m_s']:5.2f} m/s {r['step']:11s} t63 sim {r['sim_t63_ms']:5.1f} model {r['model_t63_ms']:5.1f}"
              f" ms; t90 sim {r['sim_t90_ms']:5.1f} model {r['model_t90_ms']:5.1f} ms")
    sim = simulator_values()
    params = {k: {"identified": model.values[k], "simulator": sim[k]} for k in PARAM_NAMES}
    for k, p in params.items():
        fixed = " (fixed)" if k in model.fit_info["fixed"] else ""
        print(f"  {k:18s} {p['identified']:12.5g}  simulator {p['simulator']:12.5g}{fixed}")
    if args.export:
        doc = export_document(model, validity=validity_from_records(train), metrics={"held_out": held})
        with open(args.export, "w") as fh:
            json.dump(doc, fh, indent=1)
        print(f"export: {args.export} (c_eq {doc['c_min_n_s_per_m']:.0f} .. {doc['c_max_n_s_per_m']:.0f} N*s/m)")
    result = {"fit_time_s": model.fit_info["fit_time_s"], "fit_cpu_s": model.fit_info["fit_cpu_s"], "nfev": model.fit_info["nfev"], "held_out": held,
              "steps": steps, "parameters": params}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
