"""The simulator's noise-free force for a given motion and commanded voltage: the truth that an
identified input lag is checked against.

The chain is the simulated rig's own: amplifier output stage (small-signal lag, slew and current
limit, `amplifier_model.amplifier_step`) -> piezo stack (rate-independent Bouc-Wen hysteresis and a
first-order lag, `piezo.piezo_step`) -> valve gap and hydraulics (`damper.damper_step`, oil temperature
held). The command takes effect at the sample times given (no serial transit, no sample delivery
latency): what is left of an identified lag beyond this truth is the rig's command path.
"""

from __future__ import annotations

import numpy as np
from pzdrig.rig.sim.amplifier_model import AMS_V, N_AMP_STATE, AmplifierParams, amplifier_step
from pzdrig.rig.sim.damper import DamperParams, damper_step, initial_damper_state
from pzdrig.rig.sim.piezo import PZS_S, PiezoParams, initial_piezo_state, piezo_step, walk_voltage

from pzdrig.numba_cache import cached_njit


@cached_njit
def _driven(ds, dp, pzs, pz, ams, am, slew, capacitance, t, x, v, command, substeps, out):
    """out[k]: force (N) at sample k; between samples k-1 and k the motion is linear and the command is
    command[k] (the setpoint in force at sample k)."""
    out[0] = damper_step(ds, dp, x[0], v[0], pzs[PZS_S], 1e-6, False)
    for k in range(1, len(t)):
        h = (t[k] - t[k - 1]) / substeps
        f = 0.0
        for j in range(1, substeps + 1):
            w = j / substeps
            volts = amplifier_step(ams, am, command[k], slew, capacitance, h)
            s = piezo_step(pzs, pz, volts, h)
            f = damper_step(ds, dp, x[k - 1] + (x[k] - x[k - 1]) * w, v[k - 1] + (v[k] - v[k - 1]) * w, s, h,
                            False)
        out[k] = f
    return out


def force_response_true(time_s: np.ndarray, displacement_m: np.ndarray, velocity_m_s: np.ndarray,
                        voltage_command_v: np.ndarray, temperature_c: float = 40.0,
                        voltage_history_v: tuple[float, ...] = (), substeps: int = 10,
                        slew_v_per_s: float | None = None, damper: DamperParams | None = None,
                        piezo: PiezoParams | None = None, amplifier: AmplifierParams | None = None) -> np.ndarray:
    """Force (N) at each sample of a record (displacement from mid-stroke, m; velocity, m/s) with the
    stack commanded to ``voltage_command_v`` (V per sample, -20..150 V) at ``temperature_c`` (held).

    The stack starts virgin at 0 V and is walked quasi-statically through ``voltage_history_v`` (the
    setpoints before the record, in order: the hysteresis is rate-independent, so their turning points
    fix its state) and the first command; the hydraulics start at rest at the precharge pressure.
    ``substeps`` integration steps per sample interval (10 at 1 kHz: 0.1 ms, a thirtieth of the stack lag).
    """
    command = np.ascontiguousarray(voltage_command_v, float)
    if np.any(command < -20.0) or np.any(command > 150.0):
        raise ValueError("voltage_command_v outside -20..150 V")
    dparams, pparams, aparams = damper or DamperParams(), piezo or PiezoParams(), amplifier or AmplifierParams()
    pzs = initial_piezo_state(0.0, pparams)
    walk_voltage(pzs, pparams.as_array(), (*voltage_history_v, float(command[0])))
    ams = np.zeros(N_AMP_STATE)
    ams[AMS_V] = command[0]
    out = np.empty(len(command))
    return _driven(initial_damper_state(dparams, temperature_c), dparams.as_array(), pzs, pparams.as_array(),
                   ams, aparams.as_array(), float(slew_v_per_s or aparams.default_slew_v_per_s),
                   float(pparams.capacitance_f), np.ascontiguousarray(time_s, float),
                   np.ascontiguousarray(displacement_m, float), np.ascontiguousarray(velocity_m_s, float),
                   command, int(substeps), out)


def run_truth_forces(steps: list[dict], records: list) -> list[np.ndarray]:
    """The truth force of each record of one run (objects with ``time_s``, ``displacement_m``,
    ``velocity_m_s``, ``input_u`` (the commanded voltage per sample), ``damper_temperature_c`` and
    ``provenance["step"]``), in step order: each step's stack starts from the setpoints of the steps
    before it (``steps``: run.json's step documents; their ``voltage_commands`` or ``voltage_v``)."""
    by_index = {int(s["index"]): s for s in steps}
    history: list[float] = []
    out = []
    for record in sorted(records, key=lambda r: r.provenance["step"]):
        step = by_index[int(record.provenance["step"])]
        temperature = (float(np.mean(record.damper_temperature_c)) if record.damper_temperature_c is not None
                       else 40.0)
        out.append(force_response_true(record.time_s, record.displacement_m, record.velocity_m_s, record.input_u,
                                       temperature, tuple(history)))
        history += [float(c["voltage_v"]) for c in step.get("voltage_commands") or [{"voltage_v": step["voltage_v"]}]]
    return out
