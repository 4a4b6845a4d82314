"""Closed-loop time simulation of the half-car, numba-compiled.

Per step dt (the controller period): measure the state, the law picks c_i, the damper (ideal or a
model kernel) produces the leg force T_i, which is held over the step (zero-order hold, as a
sampled controller does); the plate with its springs is advanced by classical RK4 with the road
input taken on the half-step grid.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pzdrig.control.damper import DamperInLoop, ideal_damper
from pzdrig.control.excitation import RoadInput
from pzdrig.control.halfcar import HalfCarParams
from pzdrig.control.laws import LAW_NAMES, Law, requested_damping
from pzdrig.control.plate import N_COLUMNS, plate_geometry, record_step, rk4_step, sense_legs

from pzdrig.numba_cache import cached_njit


@dataclass(frozen=True)
class LawSpec:
    """A control law and its parameters: alpha (-), damping values in N s/m."""

    law: Law
    alpha: float = 1.0
    c_passive_n_s_m: float = 2500.0
    c_sky_n_s_m: float = 10000.0
    c_ground_n_s_m: float = 10000.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"LawSpec.alpha={self.alpha} must be in [0, 1]")
        for name in ("c_passive_n_s_m", "c_sky_n_s_m", "c_ground_n_s_m"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"LawSpec.{name}={getattr(self, name)} must be >= 0")

    @classmethod
    def named(cls, name: str, **kw) -> LawSpec:
        """'passive', 'comfort' (alpha=1), 'wheel-force' (alpha=0), 'blend' (give alpha), 'skyhook',
        'skyhook-onoff', 'groundhook', 'groundhook-onoff'."""
        if name not in LAW_NAMES:
            raise ValueError(f"law {name!r} is unknown; choose one of {sorted(LAW_NAMES)}")
        if name == "comfort":
            kw.setdefault("alpha", 1.0)
        elif name == "wheel-force":
            kw.setdefault("alpha", 0.0)
        return cls(LAW_NAMES[name], **kw)

    def as_array(self) -> np.ndarray:
        return np.array([self.alpha, self.c_passive_n_s_m, self.c_sky_n_s_m, self.c_ground_n_s_m])


@dataclass
class SimResult:
    """Time histories (SI) at the controller instants t_k = k dt, legs along the last axis."""

    time_s: np.ndarray
    z_m: np.ndarray
    phi_rad: np.ndarray
    acc_k_m_s2: np.ndarray
    spring_force_n: np.ndarray
    damper_force_n: np.ndarray
    rel_velocity_m_s: np.ndarray
    travel_m: np.ndarray  # zeta_i - y_i (compression > 0)
    damping_cmd_n_s_m: np.ndarray
    damper_input: np.ndarray
    params: HalfCarParams
    law: LawSpec
    damper_name: str
    road: dict = field(default_factory=dict)

    @property
    def fs_hz(self) -> float:
        return 1.0 / (self.time_s[1] - self.time_s[0])


@cached_njit(nogil=True)  # a whole run: other threads (a service's CAN reader) keep running
def run_loop_ideal(dt, zeta_h, zeta_dot_h, p, law, lp, c_min, c_max):
    """Closed loop with the ideal damper T = c V; returns the (n_steps, 16) record (see ``simulate``)."""
    n_steps = (zeta_h.shape[0] - 1) // 2
    xs, d, kk = plate_geometry(p)
    x = np.zeros(4)
    out = np.empty((n_steps, N_COLUMNS))
    buf = np.empty((7, 2))
    r, v, s, body_v, road_v, c_cmd, tf = buf[0], buf[1], buf[2], buf[3], buf[4], buf[5], buf[6]
    work = np.zeros((4, 2))
    scratch = np.empty((5, 4))
    for step in range(n_steps):
        j = 2 * step
        sense_legs(x, xs, kk, zeta_h[j], zeta_dot_h[j], r, v, s, body_v, road_v)
        requested_damping(law, lp, c_min, c_max, v, s, d, body_v, road_v, work, c_cmd)
        for i in range(2):
            tf[i] = c_cmd[i] * v[i]
        record_step(out[step], step * dt, x, d, s, tf, v, r, c_cmd, c_cmd)
        rk4_step(x, zeta_h[j], zeta_h[j + 1], zeta_h[j + 2], tf, p, dt, scratch)
    return out


def simulate(
    params: HalfCarParams, road: RoadInput, law: LawSpec, damper: DamperInLoop | None = None
) -> SimResult:
    """Run the closed loop over the whole road input; the plate starts at rest in static equilibrium."""
    damper = damper or ideal_damper()
    args = (
        road.dt_s,
        np.ascontiguousarray(road.zeta_m),
        np.ascontiguousarray(road.zeta_dot_m_s),
        params.as_array(),
        int(law.law),
        law.as_array(),
        damper.c_min_n_s_m,
        damper.c_max_n_s_m,
    )
    if damper.ideal:
        out = run_loop_ideal(*args)
    elif damper.sim_pzd is not None:
        from pzdrig.control.loop_sim_pzd import run_loop_sim_pzd

        a = damper.sim_pzd
        out = run_loop_sim_pzd(
            *args,
            damper.c_grid,
            damper.u_grid,
            a.dp,
            a.ds0,
            a.pz,
            a.pzs0,
            a.am,
            a.ams0,
            a.slew_v_per_s,
            a.substeps,
        )
    else:
        from pzdrig.control.loop_model import run_loop_model

        out = run_loop_model(
            *args,
            np.asarray(damper.kernel_params, dtype=float),
            np.asarray(damper.kernel_state, dtype=float),
            damper.c_grid,
            damper.u_grid,
            damper.input_lag_s,
            damper.lag_in_kernel,
        )
    return SimResult(
        time_s=out[:, 0],
        z_m=out[:, 1],
        phi_rad=out[:, 2],
        acc_k_m_s2=out[:, 3],
        spring_force_n=out[:, 4:6],
        damper_force_n=out[:, 6:8],
        rel_velocity_m_s=out[:, 8:10],
        travel_m=out[:, 10:12],
        damping_cmd_n_s_m=out[:, 12:14],
        damper_input=out[:, 14:16],
        params=params,
        law=law,
        damper_name=damper.name,
        road=dict(road.description),
    )
