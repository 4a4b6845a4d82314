"""Semi-active piezo damper: double-acting single-rod cylinder with a piezo-controlled bypass valve.

Model (SI, absolute pressures):

- Chamber 1 (cap side, area A1) and chamber 2 (rod side, A2 = A1 - A_rod), volumes
  V1 = V10 + A1 x, V2 = V20 - A2 x (x = rod extension), oil compressibility through an effective
  bulk modulus (oil + hose + entrained air): dp_i/dt = beta / V_i * (net inflow_i).
- Bypass valve: an annular gap of circumference w, land length L and height h = h_open - s (s = piezo
  extension, clamped at h_stop). Pressure drop = laminar (Hagen-Poiseuille slot) + turbulent (orifice):
  dp = 12 mu L / (w h^3) Q + rho / (2 Cd^2 (w h)^2) Q|Q|.
  More voltage -> larger stack extension -> smaller gap -> more damping.
- Rod-volume compensation: a gas accumulator (polytropic, p V^n = const) connected through a shuttle
  valve to the lower-pressure chamber (smooth switch), through a laminar port.
- Seal friction: Coulomb (tanh-regularised) + viscous.
- Oil temperature: C dT/dt = P_dissipated - H (T - T_ambient); viscosity mu = mu_ref exp(-k (T - T_ref)).
- Cavitation: chamber pressures never fall below the vapour pressure.

Force convention: ``force_n`` is the force the actuator applies to the rod in the +x direction
(positive = pulling/extending), F = p2 A2 - p1 A1 + p_atm A_rod + friction.

The pressure sub-system is stiff (time constants of tens of microseconds at the largest gap); it is
integrated with a linearly implicit (Rosenbrock-Euler) step, the rest explicitly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pzdrig.rig.sim.piezo import PiezoParams, initial_piezo_state, piezo_step, walk_voltage

from pzdrig.numba_cache import cached_njit

P_ATM_PA = 101_325.0

# parameter vector layout
(
    DP_A1,
    DP_AROD,
    DP_V10,
    DP_V20,
    DP_BETA,
    DP_W,
    DP_L,
    DP_H_OPEN,
    DP_H_STOP,
    DP_CD,
    DP_RHO,
    DP_MU_REF,
    DP_T_REF,
    DP_MU_K,
    DP_FC,
    DP_VS,
    DP_BV,
    DP_P0,
    DP_VG0,
    DP_N,
    DP_G_ACC,
    DP_P_SW,
    DP_C_TH,
    DP_H_TH,
    DP_T_AMB,
    DP_P_VAP,
) = range(26)
N_DAMPER_PARAMS = 26

# state vector layout
DS_P1, DS_P2, DS_VG, DS_T, DS_F, DS_Q, DS_GAP, DS_E = range(8)
N_DAMPER_STATE = 8


@dataclass(frozen=True)
class DamperParams:
    """Damper geometry, oil and thermal constants (SI). Defaults: c_eq ~ 750..45,000 N*s/m at 1 Hz, 22 mm."""

    bore_diameter_m: float = 0.032
    rod_diameter_m: float = 0.016
    stroke_m: float = 0.100  # +-50 mm about mid-stroke
    chamber_dead_volume_m3: float = 5.0e-5  # per chamber: end clearance + hose to the valve block
    bulk_modulus_pa: float = 0.6e9  # effective, oil + hose + air
    valve_gap_width_m: float = 0.0785  # annulus circumference (25 mm valve spool)
    valve_gap_length_m: float = 0.0005
    valve_gap_open_m: float = 145.13e-6  # gap at zero stack extension
    valve_gap_stop_m: float = 5.0e-6  # mechanical stop: the valve never closes fully
    discharge_coefficient: float = 0.7
    oil_density_kg_m3: float = 870.0
    viscosity_ref_pa_s: float = 0.0278  # ISO VG 32 at 40 degC
    viscosity_ref_temperature_c: float = 40.0
    viscosity_temperature_coefficient_per_k: float = 0.030
    seal_coulomb_friction_n: float = 15.0
    seal_stribeck_velocity_m_s: float = 0.002
    seal_viscous_friction_n_s_m: float = 80.0
    accumulator_precharge_pa: float = 1.0e6  # absolute, at mid-stroke
    accumulator_gas_volume_m3: float = 1.0e-4
    accumulator_polytropic_index: float = 1.3
    accumulator_port_conductance_m3_s_pa: float = 2.0e-9
    shuttle_switch_pressure_pa: float = 2.0e4
    heat_capacity_j_k: float = 2500.0  # oil + cylinder + valve block
    heat_transfer_w_k: float = 3.0
    ambient_temperature_c: float = 25.0
    vapour_pressure_pa: float = 2.0e3

    @property
    def cap_area_m2(self) -> float:
        return math.pi / 4 * self.bore_diameter_m**2

    @property
    def rod_area_m2(self) -> float:
        return math.pi / 4 * self.rod_diameter_m**2

    def as_array(self) -> np.ndarray:
        a1 = self.cap_area_m2
        arod = self.rod_area_m2
        half = self.stroke_m / 2
        return np.array(
            [
                a1,
                arod,
                a1 * half + self.chamber_dead_volume_m3,
                (a1 - arod) * half + self.chamber_dead_volume_m3,
                self.bulk_modulus_pa,
                self.valve_gap_width_m,
                self.valve_gap_length_m,
                self.valve_gap_open_m,
                self.valve_gap_stop_m,
                self.discharge_coefficient,
                self.oil_density_kg_m3,
                self.viscosity_ref_pa_s,
                self.viscosity_ref_temperature_c,
                self.viscosity_temperature_coefficient_per_k,
                self.seal_coulomb_friction_n,
                self.seal_stribeck_velocity_m_s,
                self.seal_viscous_friction_n_s_m,
                self.accumulator_precharge_pa,
                self.accumulator_gas_volume_m3,
                self.accumulator_polytropic_index,
                self.accumulator_port_conductance_m3_s_pa,
                self.shuttle_switch_pressure_pa,
                self.heat_capacity_j_k,
                self.heat_transfer_w_k,
                self.ambient_temperature_c,
                self.vapour_pressure_pa,
            ]
        )


def initial_damper_state(params: DamperParams, temperature_c: float | None = None) -> np.ndarray:
    """At rest at mid-stroke: both chambers and the gas at the precharge pressure."""
    st = np.zeros(N_DAMPER_STATE)
    st[DS_P1] = st[DS_P2] = params.accumulator_precharge_pa
    st[DS_VG] = params.accumulator_gas_volume_m3
    st[DS_T] = params.ambient_temperature_c if temperature_c is None else temperature_c
    st[DS_GAP] = params.valve_gap_open_m
    return st


@cached_njit
def viscosity_pa_s(dp, temperature_c):
    """Dynamic viscosity (Pa*s) at the oil temperature: exponential law about the reference."""
    return dp[DP_MU_REF] * math.exp(-dp[DP_MU_K] * (temperature_c - dp[DP_T_REF]))


@cached_njit
def gap_flow(dp, delta_p, gap_m, mu):
    """Flow (m^3/s) through the gap for a pressure drop delta_p (Pa), and its derivative dQ/d(dp)."""
    w = dp[DP_W]
    r_lam = 12.0 * mu * dp[DP_L] / (w * gap_m**3)
    area = w * gap_m * dp[DP_CD]
    r_turb = dp[DP_RHO] / (2.0 * area * area)
    root = math.sqrt(r_lam * r_lam + 4.0 * r_turb * abs(delta_p))
    q = 2.0 * delta_p / (r_lam + root)
    return q, 1.0 / (r_lam + 2.0 * r_turb * abs(q))


@cached_njit
def damper_step(ds, dp, x, v, stack_extension_m, dt, thermal):
    """Advance the damper by dt at rod position x (m, from mid-stroke) and velocity v (m/s).

    Updates ds in place (pressures, gas volume, temperature if ``thermal``, force, bypass flow, gap,
    dissipated energy) and returns the rod force (N).
    """
    a1 = dp[DP_A1]
    arod = dp[DP_AROD]
    a2 = a1 - arod
    beta = dp[DP_BETA]
    v1 = dp[DP_V10] + a1 * x
    v2 = dp[DP_V20] - a2 * x
    gap = dp[DP_H_OPEN] - stack_extension_m
    if gap < dp[DP_H_STOP]:
        gap = dp[DP_H_STOP]
    mu = viscosity_pa_s(dp, ds[DS_T])
    p1 = ds[DS_P1]
    p2 = ds[DS_P2]
    p_acc = dp[DP_P0] * (dp[DP_VG0] / ds[DS_VG]) ** dp[DP_N]
    # shuttle: the accumulator feeds the lower-pressure chamber
    sw = 0.5 * (1.0 + math.tanh((p1 - p2) / dp[DP_P_SW]))  # 1 -> chamber 2 is the low side
    g = dp[DP_G_ACC]
    g1 = g * (1.0 - sw)
    g2 = g * sw
    q21, dq = gap_flow(dp, p2 - p1, gap, mu)
    k1 = beta / v1
    k2 = beta / v2
    f1 = k1 * (-a1 * v + q21 + g1 * (p_acc - p1))
    f2 = k2 * (a2 * v - q21 + g2 * (p_acc - p2))
    # linearly implicit Euler: (I - dt J) d = dt f
    j11 = -k1 * (dq + g1)
    j12 = k1 * dq
    j21 = k2 * dq
    j22 = -k2 * (dq + g2)
    m11 = 1.0 - dt * j11
    m12 = -dt * j12
    m21 = -dt * j21
    m22 = 1.0 - dt * j22
    det = m11 * m22 - m12 * m21
    d1 = dt * (f1 * m22 - m12 * f2) / det
    d2 = dt * (m11 * f2 - m21 * f1) / det
    p1n = p1 + d1
    p2n = p2 + d2
    if p1n < dp[DP_P_VAP]:
        p1n = dp[DP_P_VAP]
    if p2n < dp[DP_P_VAP]:
        p2n = dp[DP_P_VAP]
    # flows at the new pressures (mass-consistent gas volume update)
    q21n = q21 + dq * ((p2n - p1n) - (p2 - p1))
    qa1 = g1 * (p_acc - p1n)
    qa2 = g2 * (p_acc - p2n)
    ds[DS_VG] += (qa1 + qa2) * dt
    ds[DS_P1] = p1n
    ds[DS_P2] = p2n
    friction = dp[DP_FC] * math.tanh(v / dp[DP_VS]) + dp[DP_BV] * v
    force = p2n * a2 - p1n * a1 + P_ATM_PA * arod + friction
    power = q21n * (p2n - p1n) + friction * v + qa1 * (p_acc - p1n) + qa2 * (p_acc - p2n)
    if thermal:
        ds[DS_T] += dt * (power - dp[DP_H_TH] * (ds[DS_T] - dp[DP_T_AMB])) / dp[DP_C_TH]
    ds[DS_F] = force
    ds[DS_Q] = q21n
    ds[DS_GAP] = gap
    ds[DS_E] += power * dt
    return force


@cached_njit
def _prescribed_cycles(ds, dp, pzs, pz, voltage_v, amplitude_m, omega, dt, n_warm, n_cycle, out):
    """Sinusoidal motion x = A sin(wt), voltage held; records one cycle after warm-up into ``out``.

    out[k] = (x, v, F, gap). Returns the energy dissipated (J) over the recorded cycle (loop integral).
    """
    t = 0.0
    for _ in range(n_warm):
        x = amplitude_m * math.sin(omega * t)
        v = amplitude_m * omega * math.cos(omega * t)
        s = piezo_step(pzs, pz, voltage_v, dt)
        damper_step(ds, dp, x, v, s, dt, False)
        t += dt
    energy = 0.0
    x_prev = amplitude_m * math.sin(omega * t)
    for k in range(n_cycle):
        t += dt
        x = amplitude_m * math.sin(omega * t)
        v = amplitude_m * omega * math.cos(omega * t)
        s = piezo_step(pzs, pz, voltage_v, dt)
        f = damper_step(ds, dp, x, v, s, dt, False)
        energy += f * (x - x_prev)
        x_prev = x
        out[k, 0] = x
        out[k, 1] = v
        out[k, 2] = f
        out[k, 3] = ds[DS_GAP]
    return energy


@dataclass(frozen=True)
class CycleResult:
    """One steady cycle of prescribed sinusoidal motion (noise-free)."""

    equivalent_damping_n_s_m: float
    energy_j: float
    displacement_m: np.ndarray = field(repr=False)
    velocity_m_s: np.ndarray = field(repr=False)
    force_n: np.ndarray = field(repr=False)
    gap_m: np.ndarray = field(repr=False)


def steady_cycle(
    voltage_v: float,
    amplitude_m: float,
    frequency_hz: float,
    temperature_c: float = 40.0,
    voltage_path_v: tuple[float, ...] = (),
    damper: DamperParams | None = None,
    piezo: PiezoParams | None = None,
    steps_per_cycle: int = 20_000,
    warmup_cycles: int = 2,
) -> CycleResult:
    """Run the noise-free damper at constant oil temperature and return one steady cycle.

    The stack starts virgin at 0 V, is driven slowly through ``voltage_path_v`` (piezo hysteresis:
    the extension at a voltage depends on the path) and then to ``voltage_v``.
    """
    if not -20.0 <= voltage_v <= 150.0:
        raise ValueError(f"voltage_v={voltage_v} outside -20..150 V")
    if amplitude_m <= 0 or frequency_hz <= 0:
        raise ValueError(f"amplitude_m={amplitude_m} and frequency_hz={frequency_hz} must be > 0")
    dparams = damper or DamperParams()
    pparams = piezo or PiezoParams()
    dp = dparams.as_array()
    pz = pparams.as_array()
    ds = initial_damper_state(dparams, temperature_c)
    pzs = initial_piezo_state(0.0, pparams)
    walk_voltage(pzs, pz, (*voltage_path_v, voltage_v))
    omega = 2 * math.pi * frequency_hz
    dt = 1.0 / (frequency_hz * steps_per_cycle)
    out = np.empty((steps_per_cycle, 4))
    energy = _prescribed_cycles(
        ds,
        dp,
        pzs,
        pz,
        float(voltage_v),
        amplitude_m,
        omega,
        dt,
        warmup_cycles * steps_per_cycle,
        steps_per_cycle,
        out,
    )
    c_eq = energy / (math.pi * omega * amplitude_m**2)
    return CycleResult(c_eq, energy, out[:, 0].copy(), out[:, 1].copy(), out[:, 2].copy(), out[:, 3].copy())


def equivalent_damping_true(
    voltage_v: float,
    amplitude_m: float,
    frequency_hz: float,
    temperature_c: float = 40.0,
    voltage_path_v: tuple[float, ...] = (),
    damper: DamperParams | None = None,
    piezo: PiezoParams | None = None,
) -> float:
    """The simulator's noise-free c_eq (N*s/m) = energy per steady cycle / (pi * omega * A^2).

    Oil temperature is held at ``temperature_c`` (no self-heating during the evaluation). The stack is
    virgin at 0 V and ramped to ``voltage_v`` (via ``voltage_path_v`` if given: piezo hysteresis).
    """
    return steady_cycle(
        voltage_v, amplitude_m, frequency_hz, temperature_c, voltage_path_v, damper, piezo
    ).equivalent_damping_n_s_m
