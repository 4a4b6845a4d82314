"""The whole rig plant in one compiled kernel: amplifier -> stack -> damper <- actuator.

``Plant`` owns the state vectors and advances them in fixed internal steps (default 20 kHz) up to a
requested time, recording noise-free samples (x, v, F, temperature, amplifier voltage and current,
position reference) on the sample clock; ``spbuf`` is the setpoint ring the STREAM reference plays. Callers (the firmware) hold ``Plant.lock`` while changing commands.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

import numpy as np
from pzdrig.rig.sim.actuator import (
    AC_ENABLED,
    AC_MODE,
    AC_PS_TARGET,
    AC_RAMP_TARGET,
    AC_RAMP_V,
    AC_SP_END,
    AC_SP_PERIOD,
    AC_SP_WRITTEN,
    AS_APPROACH,
    AS_PS,
    AS_SP_FLAG,
    AS_SP_POS,
    AS_X,
    AS_XREF,
    MODE_HOLD,
    MODE_STREAM,
    N_ACT_CMD,
    N_ACT_STATE,
    SP_FLAG_OK,
    ActuatorParams,
    actuator_step,
    reference_step,
)
from pzdrig.rig.sim.amplifier_model import AMS_I, AMS_V, N_AMP_STATE, AmplifierParams, amplifier_step
from pzdrig.rig.sim.damper import DS_F, DS_T, DamperParams, damper_step, initial_damper_state
from pzdrig.rig.sim.piezo import PZ_CAP, PiezoParams, initial_piezo_state, piezo_step

from pzdrig.numba_cache import cached_njit

# amplifier command vector
AMC_TARGET, AMC_SLEW = range(2)
# sample record columns
SR_T, SR_X, SR_V, SR_F, SR_TEMP, SR_VOLT, SR_CURR, SR_XREF = range(8)
N_SR = 8
SETPOINT_CAPACITY = 4096
"""Points the setpoint ring holds by default (the firmware's buffer)."""


@dataclass(frozen=True)
class PlantParams:
    damper: DamperParams = field(default_factory=DamperParams)
    piezo: PiezoParams = field(default_factory=PiezoParams)
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    amplifier: AmplifierParams = field(default_factory=AmplifierParams)
    internal_rate_hz: float = 20_000.0
    initial_temperature_c: float = 40.0


@cached_njit(nogil=True)
def run_steps(
    n_steps, t0, dt, ds, dp, pzs, pz, acs, ap, acmd, spbuf, ams, am, amcmd, t_next_sample, sample_period, out
):
    """Advance n_steps of dt from t0; record samples at t_next_sample + k*sample_period into out.

    Returns (number of samples recorded, next sample time).
    """
    n_rec = 0
    t = t0
    x_prev = acs[AS_X]
    v_prev = acs[1]
    f_prev = ds[DS_F]
    r_prev = acs[AS_XREF]
    for _ in range(n_steps):
        volt = amplifier_step(ams, am, amcmd[AMC_TARGET], amcmd[AMC_SLEW], pz[PZ_CAP], dt)
        s = piezo_step(pzs, pz, volt, dt)
        reference_step(acs, acmd, spbuf, dt)
        actuator_step(acs, ap, acmd, ds[DS_F], dt)
        f = damper_step(ds, dp, acs[AS_X], acs[1], s, dt, True)
        t_new = t + dt
        while sample_period > 0.0 and t_next_sample <= t_new and n_rec < out.shape[0]:
            w = (t_next_sample - t) / dt
            out[n_rec, SR_T] = t_next_sample
            out[n_rec, SR_X] = x_prev + w * (acs[AS_X] - x_prev)
            out[n_rec, SR_V] = v_prev + w * (acs[1] - v_prev)
            out[n_rec, SR_F] = f_prev + w * (f - f_prev)
            out[n_rec, SR_TEMP] = ds[DS_T]
            out[n_rec, SR_VOLT] = volt
            out[n_rec, SR_CURR] = ams[AMS_I]
            out[n_rec, SR_XREF] = r_prev + w * (acs[AS_XREF] - r_prev)
            n_rec += 1
            t_next_sample += sample_period
        x_prev = acs[AS_X]
        v_prev = acs[1]
        f_prev = f
        r_prev = acs[AS_XREF]
        t = t_new
    return n_rec, t_next_sample


class Plant:
    """Stateful rig physics; not thread-safe by itself (use ``lock``)."""

    def __init__(self, params: PlantParams | None = None) -> None:
        self.params = params or PlantParams()
        p = self.params
        self.lock = threading.RLock()
        self.dt = 1.0 / p.internal_rate_hz
        self.time_s = 0.0
        self.dp = p.damper.as_array()
        self.ds = initial_damper_state(p.damper, p.initial_temperature_c)
        self.pz = p.piezo.as_array()
        self.pzs = initial_piezo_state(0.0, p.piezo)
        self.ap = p.actuator.as_array()
        self.acs = np.zeros(N_ACT_STATE)
        self.acs[AS_PS] = p.actuator.supply_pressure_nominal_pa
        self.acmd = np.zeros(N_ACT_CMD)
        self.acmd[AC_MODE] = MODE_HOLD
        self.acmd[AC_PS_TARGET] = p.actuator.supply_pressure_nominal_pa
        self.acmd[AC_RAMP_V] = p.actuator.neutral_ramp_velocity_m_s
        self.am = p.amplifier.as_array()
        self.ams = np.zeros(N_AMP_STATE)
        self.amcmd = np.array([0.0, p.amplifier.default_slew_v_per_s])
        self.sample_period_s = 0.0
        self.next_sample_s = 0.0
        self._buf = np.empty((4096, N_SR))
        self.spbuf = np.zeros(SETPOINT_CAPACITY)
        self.acmd[AC_SP_PERIOD] = 1e-3

    # -- commands (call with the lock held) ------------------------------------------------------
    def set_sampling(self, rate_hz: float) -> None:
        """Sample clock at rate_hz (0 = off), aligned to the next internal step."""
        self.sample_period_s = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self.next_sample_s = self.time_s + self.dt

    def set_enabled(self, enabled: bool) -> None:
        if enabled and self.acmd[AC_ENABLED] < 0.5:
            self.acs[AS_XREF] = self.acs[AS_X]  # bumpless
            self.acmd[AC_MODE] = MODE_HOLD
        self.acmd[AC_ENABLED] = 1.0 if enabled else 0.0

    def hold(self) -> None:
        self.acs[AS_XREF] = self.acs[AS_X]  # hold where the piston is
        self.acmd[AC_MODE] = MODE_HOLD

    def ramp_to(self, target_m: float, velocity_m_s: float) -> None:
        self.acmd[AC_RAMP_TARGET] = target_m
        self.acmd[AC_RAMP_V] = velocity_m_s
        self.acmd[AC_MODE] = 2

    def start_sine(
        self,
        amplitude_m: float,
        frequency_hz: float,
        offset_m: float,
        cycles: int,
        approach_velocity_m_s: float,
    ) -> None:
        from pzdrig.rig.sim.actuator import (
            AC_AMP,
            AC_CYCLES,
            AC_OFFSET,
            AC_OMEGA,
            AS_APPROACH,
            AS_CYCLES,
            AS_PHASE,
            MODE_SINE,
        )

        self.acmd[AC_AMP] = amplitude_m
        self.acmd[AC_OMEGA] = 2 * math.pi * frequency_hz
        self.acmd[AC_OFFSET] = offset_m
        self.acmd[AC_CYCLES] = cycles
        self.acmd[AC_RAMP_V] = approach_velocity_m_s
        self.acs[AS_CYCLES] = 0.0
        self.acs[AS_PHASE] = 0.0
        self.acs[AS_APPROACH] = 1.0 if abs(self.acs[AS_XREF] - offset_m) > 1e-9 else 0.0
        self.acmd[AC_MODE] = MODE_SINE

    # -- setpoint stream (STREAM mode) -----------------------------------------------------------
    def reset_setpoints(self, point_period_s: float, capacity: int | None = None) -> None:
        """Empty the setpoint ring (a new ring if ``capacity`` differs), points ``point_period_s`` apart;
        leaves STREAM mode for HOLD at the present reference."""
        if capacity is not None and capacity != self.spbuf.shape[0]:
            self.spbuf = np.zeros(int(capacity))
        if int(self.acmd[AC_MODE]) == MODE_STREAM:
            self.acmd[AC_MODE] = MODE_HOLD
        self.acmd[AC_SP_PERIOD] = point_period_s
        self.acmd[AC_SP_WRITTEN] = 0.0
        self.acmd[AC_SP_END] = 0.0
        self.acs[AS_SP_POS] = 0.0
        self.acs[AS_SP_FLAG] = SP_FLAG_OK

    def setpoint_free(self) -> int:
        """Points the ring can take now (the played ones are reusable, the one being left is not)."""
        return self.spbuf.shape[0] - int(self.acmd[AC_SP_WRITTEN]) + int(self.acs[AS_SP_POS])

    def append_setpoints(self, points_m: list[float], end: bool) -> None:
        """Append points (m); ValueError if they do not fit (see ``setpoint_free``)."""
        if len(points_m) > self.setpoint_free():
            raise ValueError(f"setpoint buffer overflow: {len(points_m)} points, {self.setpoint_free()} free")
        written = int(self.acmd[AC_SP_WRITTEN])
        cap = self.spbuf.shape[0]
        for i, point in enumerate(points_m):
            self.spbuf[(written + i) % cap] = point
        self.acmd[AC_SP_WRITTEN] = written + len(points_m)
        if end:
            self.acmd[AC_SP_END] = 1.0

    def start_stream(self, approach_velocity_m_s: float) -> None:
        """Play the ring from point 0: first a ramp from the reference to it at ``approach_velocity_m_s``."""
        self.acmd[AC_RAMP_V] = approach_velocity_m_s
        self.acs[AS_SP_POS] = 0.0
        self.acs[AS_SP_FLAG] = SP_FLAG_OK
        self.acs[AS_APPROACH] = 1.0 if abs(self.acs[AS_XREF] - self.spbuf[0]) > 1e-9 else 0.0
        self.acmd[AC_MODE] = MODE_STREAM

    def setpoint_progress(self) -> tuple[int, int]:
        """(points played, stream flag SP_FLAG_*): points whose time has come since point 0 was reached."""
        if int(self.acmd[AC_MODE]) == MODE_STREAM and self.acs[AS_APPROACH] > 0.5:
            return 0, int(self.acs[AS_SP_FLAG])
        written = int(self.acmd[AC_SP_WRITTEN])
        return min(int(self.acs[AS_SP_POS]) + 1, written), int(self.acs[AS_SP_FLAG])

    def set_supply_target(self, pressure_pa: float) -> None:
        self.acmd[AC_PS_TARGET] = pressure_pa

    def set_amplifier(self, target_v: float, slew_v_per_s: float) -> None:
        self.amcmd[AMC_TARGET] = target_v
        self.amcmd[AMC_SLEW] = slew_v_per_s

    # -- integration -----------------------------------------------------------------------------
    def advance_to(self, t_end_s: float) -> np.ndarray:
        """Integrate up to t_end_s; returns the noise-free samples taken on the way (rows: SR_*)."""
        n = int((t_end_s - self.time_s) / self.dt)
        if n <= 0:
            return self._buf[:0].copy()
        max_samples = int(n * self.dt / self.sample_period_s) + 2 if self.sample_period_s > 0 else 1
        if max_samples > self._buf.shape[0]:
            self._buf = np.empty((max_samples, N_SR))
        n_rec, self.next_sample_s = run_steps(
            n,
            self.time_s,
            self.dt,
            self.ds,
            self.dp,
            self.pzs,
            self.pz,
            self.acs,
            self.ap,
            self.acmd,
            self.spbuf,
            self.ams,
            self.am,
            self.amcmd,
            self.next_sample_s,
            self.sample_period_s,
            self._buf,
        )
        self.time_s += n * self.dt
        return self._buf[:n_rec].copy()

    # -- truth (noise-free state) ----------------------------------------------------------------
    def truth(self) -> dict:
        from pzdrig.rig.sim.actuator import AS_CYCLES, AS_FCMD, AS_V
        from pzdrig.rig.sim.amplifier_model import AMS_I, AMS_ILIMIT, AMS_SLEWING
        from pzdrig.rig.sim.damper import DS_GAP, DS_P1, DS_P2

        return {
            "time_s": self.time_s,
            "displacement_m": float(self.acs[AS_X]),
            "velocity_m_s": float(self.acs[AS_V]),
            "reference_m": float(self.acs[AS_XREF]),
            "force_n": float(self.ds[DS_F]),
            "actuator_force_n": float(self.acs[AS_FCMD]),
            "cycles_done": int(self.acs[AS_CYCLES]),
            "mode": int(self.acmd[AC_MODE]),
            "hydraulics_enabled": bool(self.acmd[AC_ENABLED] > 0.5),
            "supply_pressure_pa": float(self.acs[AS_PS]),
            "damper_temperature_c": float(self.ds[DS_T]),
            "chamber_pressures_pa": [float(self.ds[DS_P1]), float(self.ds[DS_P2])],
            "valve_gap_m": float(self.ds[DS_GAP]),
            "stack_extension_m": float(self.pzs[1]),
            "amplifier_voltage_v": float(self.ams[AMS_V]),
            "amplifier_current_a": float(self.ams[AMS_I]),
            "amplifier_slewing": bool(self.ams[AMS_SLEWING] > 0.5),
            "amplifier_current_limited": bool(self.ams[AMS_ILIMIT] > 0.5),
        }
