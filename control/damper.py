"""Dampers in the loop: the ideal damper and the adapter for an identified controller model.

A model damper runs ``identify.kernels.step`` once per leg and time step (see identify/README.md)::

    force_n = step(state: float64[:], coeffs: float64[:], x_m: float, v_m_s: float, u: float, dt_s: float)

``x_m``/``v_m_s`` are the damper extension from the static position and its rate (V_i = -v_m_s in
``control.halfcar``), ``u`` the commanded input (PZD: stack voltage, V), ``state`` the model's
per-leg state (updated in place), and the result the force resisting extension (N, F ~ +c v).
The force on the body is T_i = -(force_n - force_rest_n), force_rest_n the model's force at rest
(x = 0, v = 0) at the initial input U(c_min): a static force such as the accumulator's gas force
is carried by the static equilibrium, like the spring preload, instead of acting as a step at t = 0.

The law asks for a damping c; ``c_grid``/``u_grid`` tabulate the model's monotone inverse map
c -> U (``input_for_damping``, 256 log-spaced points), interpolated in the loop. The input lag
(``input_lag_s``) is applied inside ``step`` (``coeffs[2]``); ``lag_in_kernel = False`` makes the
loop apply a first-order lag itself instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class DamperInLoop:
    """Everything the numba loop needs to know about one damper type (SI)."""

    name: str
    c_min_n_s_m: float
    c_max_n_s_m: float
    kernel_params: np.ndarray = field(default_factory=lambda: np.zeros(1))
    kernel_state: np.ndarray = field(default_factory=lambda: np.zeros(1))
    c_grid: np.ndarray = field(default_factory=lambda: np.zeros(0))
    u_grid: np.ndarray = field(default_factory=lambda: np.zeros(0))
    input_lag_s: float = 0.0
    lag_in_kernel: bool = False
    ideal: bool = True
    u_unit: str = "n_s_m"
    #: the export's "validity" ranges (amplitude_m, frequency_hz, velocity_m_s, ...)
    validity: dict | None = None
    model_name: str = "ideal"
    #: ``control.loop_sim_pzd.SimPzdArrays`` when the rig.sim PZD physics itself is the damper
    sim_pzd: Any = None

    def __post_init__(self) -> None:
        if not (0.0 < self.c_min_n_s_m < self.c_max_n_s_m and np.isfinite(self.c_max_n_s_m)):
            raise ValueError(
                f"damper {self.name!r}: need 0 < c_min_n_s_m ({self.c_min_n_s_m}) < c_max_n_s_m ({self.c_max_n_s_m})"
            )
        if self.input_lag_s < 0.0:
            raise ValueError(f"damper {self.name!r}: input_lag_s={self.input_lag_s} must be >= 0")
        if self.c_grid.size == 0:
            self.c_grid = np.array([self.c_min_n_s_m, self.c_max_n_s_m])
            self.u_grid = self.c_grid.copy()
        if self.c_grid.shape != self.u_grid.shape or np.any(np.diff(self.c_grid) <= 0):
            raise ValueError(f"damper {self.name!r}: c_grid must be strictly increasing and match u_grid")


def ideal_damper(c_min_n_s_m: float = 750.0, c_max_n_s_m: float = 45000.0) -> DamperInLoop:
    """T = c V exactly, no lag; c in [c_min, c_max] for the controlled laws."""
    return DamperInLoop("ideal", c_min_n_s_m, c_max_n_s_m)


def tabulate_inverse_map(model: Any, n: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Tabulate ``model.input_for_damping`` on a log-spaced c grid over [c_min, c_max]."""
    c = np.geomspace(float(model.c_min), float(model.c_max), n)
    u = np.array([float(model.input_for_damping(float(ci))) for ci in c])
    if not np.all(np.isfinite(u)):
        raise ValueError("controller model: input_for_damping returned a non-finite input on [c_min, c_max]")
    return c, u


def damper_from_controller_model(model: Any, name: str = "identified") -> DamperInLoop:
    """Wrap an ``identify.export.ControllerModel`` (see identify/README.md) for the loop.

    Uses ``c_min``, ``c_max`` (N s/m), ``input_for_damping(c) -> U``, ``input_lag_s`` (s), ``coeffs``
    (float64 array for ``identify.kernels.step``) and ``make_state()``.
    """
    missing = [
        a
        for a in ("c_min", "c_max", "input_for_damping", "input_lag_s", "coeffs", "make_state")
        if not hasattr(model, a)
    ]
    if missing:
        raise TypeError(f"controller model {type(model).__name__} lacks {missing} (see identify/README.md)")
    c_grid, u_grid = tabulate_inverse_map(model)
    return DamperInLoop(
        name=name,
        c_min_n_s_m=float(model.c_min),
        c_max_n_s_m=float(model.c_max),
        kernel_params=np.asarray(model.coeffs, dtype=float),
        kernel_state=np.asarray(model.make_state(), dtype=float),
        c_grid=c_grid,
        u_grid=u_grid,
        input_lag_s=float(model.input_lag_s),
        lag_in_kernel=True,
        ideal=False,
        u_unit="v",
        validity=(getattr(model, "document", None) or {}).get("validity"),
        model_name=str(getattr(model, "name", type(model).__name__)),
    )


def sim_pzd_damper(controller_map: DamperInLoop, substeps: int = 50) -> DamperInLoop:
    """The simulated PZD's own physics (``rig.sim``) as the damper, commanded through the c -> U map
    of ``controller_map`` (an identified export or the reference model): the truth in the loop."""
    from pzdrig.control.loop_sim_pzd import sim_pzd_arrays

    if controller_map.ideal:
        raise ValueError("sim_pzd_damper needs a model damper's c -> U map (voltage), not the ideal damper")
    return DamperInLoop(
        name=f"sim-pzd (map: {controller_map.name})",
        c_min_n_s_m=controller_map.c_min_n_s_m,
        c_max_n_s_m=controller_map.c_max_n_s_m,
        c_grid=controller_map.c_grid,
        u_grid=controller_map.u_grid,
        input_lag_s=0.0,
        ideal=False,
        u_unit="v",
        model_name="rig.sim PZD physics",
        sim_pzd=sim_pzd_arrays(
            float(np.interp(controller_map.c_min_n_s_m, controller_map.c_grid, controller_map.u_grid)),
            substeps=substeps,
        ),
    )
