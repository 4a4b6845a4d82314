"""The paper's Section 6 reproduction (2.25 Hz, alpha = 1) and its sensitivity to the unstated parameters."""

from __future__ import annotations

from pzdrig.control import scenarios
from pzdrig.control.damper import DamperInLoop
from pzdrig.control.metrics import compute_metrics
from pzdrig.control.simulate import simulate

#: Values tried for each unstated parameter (the nominal value is in ``control.scenarios``).
SENSITIVITY_GRID = {
    "pitch_inertia_kg_m2": [1500.0, 2000.0, 2500.0, 2765.0, 3072.0, 3380.0, 3700.0, 4000.0],
    "zeta0_m": [0.005, 0.0075, 0.01, 0.0134, 0.02, 0.03],
    "wavelength_m": [4.0, 6.4, 8.0, 10.0, 12.0, 14.0, 17.0, 20.0, 25.0, 30.0],
    "c_passive_n_s_m": [1000.0, 1500.0, 2000.0, 2500.0, 3000.0, 4000.0, 5000.0],
    "direction": [1, -1],
}


def run_case(scenario: scenarios.Scenario, damper: DamperInLoop | None = None) -> dict:
    """Passive and controlled metrics of one scenario (ideal damper unless ``damper`` is given)."""
    road = scenario.road_input()
    passive = simulate(scenario.params, road, scenario.passive)
    controlled = simulate(scenario.params, road, scenario.controlled, damper)
    return {
        "passive": compute_metrics(passive, scenario.settle_s),
        "controlled": compute_metrics(controlled, scenario.settle_s),
        "runs": {"passive": passive, "controlled": controlled},
    }


def sensitivity(grid: dict[str, list[float]] | None = None) -> dict[str, list[dict]]:
    """Exposure times when one unstated parameter at a time moves away from the reproduction set."""
    grid = grid or SENSITIVITY_GRID
    nominal = scenarios.fig6().info
    study: dict[str, list[dict]] = {}
    for name, values in grid.items():
        rows = []
        for value in values:
            case = run_case(scenarios.fig6(**{name: value}))
            rows.append(
                {
                    "value": value,
                    "nominal": nominal[name],
                    "exposure_passive_h": case["passive"]["exposure_reduced_comfort_h"],
                    "exposure_controlled_h": case["controlled"]["exposure_reduced_comfort_h"],
                    "acc_k_w1985_passive_m_s2": case["passive"]["acc_k_w1985_rms_m_s2"],
                    "acc_k_w1985_controlled_m_s2": case["controlled"]["acc_k_w1985_rms_m_s2"],
                }
            )
        study[name] = rows
    return study
