"""Named validation scenarios: vehicle, road input, controlled law, passive baseline, record window.

``seed-fig6`` is the reproduction of the source paper's Section 6 case (2.25 Hz kinematic input,
comfort law alpha = 1) with the unstated parameters chosen in control/README.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

from pzdrig.control import excitation
from pzdrig.control.halfcar import HalfCarParams
from pzdrig.control.simulate import LawSpec

#: Parameters the paper leaves unstated, as chosen for the reproduction (see control/README.md).
FIG6_PITCH_INERTIA_KG_M2 = 3072.0  # dynamic index 1 (i_y = 1.6 m)
FIG6_ZETA0_M = 0.0134  # road amplitude (m)
FIG6_WAVELENGTH_M = 12.0  # road wavelength; v = 2.25 Hz * 12 m = 27 m/s = 97 km/h
FIG6_C_PASSIVE_N_S_M = 2500.0  # passive damper per leg: damping ratio 0.23 of a 600 kg corner
FIG6_FREQUENCY_HZ = 2.25


@dataclass(frozen=True)
class Scenario:
    """A reproducible closed-loop case. Times in s; metrics are taken over [settle_s, duration_s]."""

    name: str
    description: str
    params: HalfCarParams
    road: Callable[[HalfCarParams, float, float], excitation.RoadInput]
    controlled: LawSpec
    passive: LawSpec
    duration_s: float = 25.0
    settle_s: float = 10.0
    dt_s: float = 1e-3
    info: dict = field(default_factory=dict)

    def road_input(self) -> excitation.RoadInput:
        return self.road(self.params, self.duration_s, self.dt_s)

    def with_(self, **changes) -> Scenario:
        return replace(self, **changes)


def fig6(
    pitch_inertia_kg_m2: float = FIG6_PITCH_INERTIA_KG_M2,
    zeta0_m: float = FIG6_ZETA0_M,
    wavelength_m: float = FIG6_WAVELENGTH_M,
    c_passive_n_s_m: float = FIG6_C_PASSIVE_N_S_M,
    frequency_hz: float = FIG6_FREQUENCY_HZ,
    alpha: float = 1.0,
    direction: int = 1,
) -> Scenario:
    """The paper's Section 6 case with the given unstated parameters (``direction``: see excitation.kinematic)."""
    params = HalfCarParams(pitch_inertia_kg_m2=pitch_inertia_kg_m2)

    def road(p: HalfCarParams, duration_s: float, dt_s: float) -> excitation.RoadInput:
        return excitation.kinematic(
            zeta0_m, frequency_hz, wavelength_m, p.wheelbase_m, duration_s, dt_s, direction=direction
        )

    return Scenario(
        name="seed-fig6",
        description=f"kinematic {frequency_hz} Hz, zeta0 {zeta0_m * 1e3:g} mm, L {wavelength_m:g} m, comfort law alpha={alpha}",
        params=params,
        road=road,
        controlled=LawSpec.named("blend", alpha=alpha),
        passive=LawSpec.named("passive", c_passive_n_s_m=c_passive_n_s_m),
        info={
            "pitch_inertia_kg_m2": pitch_inertia_kg_m2,
            "zeta0_m": zeta0_m,
            "wavelength_m": wavelength_m,
            "c_passive_n_s_m": c_passive_n_s_m,
            "frequency_hz": frequency_hz,
            "alpha": alpha,
            "direction": direction,
        },
    )


def iso8608_road(road_class: str, speed_m_s: float = 20.0, alpha: float = 1.0, seed: int = 1) -> Scenario:
    """Random ISO 8608 road of class ``road_class`` at ``speed_m_s``, 60 s."""

    def road(p: HalfCarParams, duration_s: float, dt_s: float) -> excitation.RoadInput:
        return excitation.iso8608(road_class, speed_m_s, p.wheelbase_m, duration_s, dt_s, seed=seed)

    return Scenario(
        name=f"iso8608-{road_class.lower()}",
        description=f"ISO 8608 class {road_class.upper()} road at {speed_m_s:g} m/s, law alpha={alpha}",
        params=HalfCarParams(),
        road=road,
        controlled=LawSpec.named("blend", alpha=alpha),
        passive=LawSpec.named("passive", c_passive_n_s_m=FIG6_C_PASSIVE_N_S_M),
        duration_s=60.0,
        settle_s=2.0,
        info={"road_class": road_class.upper(), "speed_m_s": speed_m_s, "alpha": alpha, "seed": seed},
    )


SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "seed-fig6": fig6,
    **{f"iso8608-{c.lower()}": (lambda c=c: iso8608_road(c)) for c in "ABCDEFGH"},
}


def get_scenario(name: str) -> Scenario:
    """Scenario by name; raises ValueError naming the known ones."""
    try:
        return SCENARIOS[name]()
    except KeyError:
        raise ValueError(f"scenario {name!r} is unknown; choose one of {sorted(SCENARIOS)}") from None


def list_scenarios() -> list[dict]:
    """Name and description of every scenario (for an API listing)."""
    return [{"name": name, "description": make().description} for name, make in SCENARIOS.items()]
