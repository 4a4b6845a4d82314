"""The model declarations: named constants agree with the declarations, ``step`` runs every declared
kernel, per-model state, the README table is generated, and the input dynamics (lag + rate limit)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from id_synth import SCALES, sine
from pzdrig.identify import kernels, model_registry
from pzdrig.identify.export import controller_model_from_dict
from pzdrig.identify.model_decl import COMMON_STATE, HEADER_FIELDS, H, S, constant_name
from pzdrig.identify.model_registry import ALL_DECLARATIONS, DECLARATIONS, MODEL_IDS, MODEL_NAMES
from pzdrig.identify.models import DamperModel

README = Path(model_registry.__file__).with_name("README.md")


def _namedtuples(module) -> dict[tuple[str, ...], tuple]:
    """Every module-level namedtuple of ints in ``module``, by its field names."""
    return {v._fields: v for v in vars(module).values()
            if isinstance(v, tuple) and hasattr(v, "_fields") and all(isinstance(i, int) for i in v)}


@pytest.mark.parametrize("decl", ALL_DECLARATIONS, ids=lambda d: d.name)
def test_named_constants_match_the_declaration_order(decl):
    """The kernel's module holds the constants for exactly this parameter and state order."""
    module = sys.modules[decl.kernel.py_func.__module__]
    tuples = _namedtuples(module)
    params = tuple(constant_name(p.name) for p in decl.params)
    assert params in tuples, f"{module.__name__} has no constants for {decl.name}'s parameters"
    assert tuple(tuples[params]) == tuple(range(len(decl.params)))
    if decl.state:
        state = tuple(constant_name(s.name) for s in decl.state)
        assert state in tuples, f"{module.__name__} has no constants for {decl.name}'s state"
        assert tuple(tuples[state]) == tuple(range(len(COMMON_STATE), decl.state_size))
    assert tuple(H) == tuple(range(len(HEADER_FIELDS))) and tuple(S) == tuple(range(len(COMMON_STATE)))


def test_registry_derives_from_the_declarations():
    assert MODEL_NAMES == ("viscous", "bingham", "tanh", "bouc-wen", "spencer", "spencer-scaled")
    assert {d.name: i for i, d in enumerate(DECLARATIONS)} == MODEL_IDS
    assert kernels.STATE_SIZE >= max(d.state_size for d in DECLARATIONS) == 14  # spencer-scaled
    for d in DECLARATIONS:
        assert len(kernels.make_state(d.name)) == d.state_size
    with pytest.raises(ValueError, match="unknown model 'nope'"):
        kernels.make_state("nope")


@pytest.mark.parametrize("decl", DECLARATIONS, ids=lambda d: d.name)
def test_step_runs_each_declared_kernel_on_its_own_state(decl):
    """``step`` (its dispatch, the common slots and the declared initial values) gives the same force as
    the declaration's kernel driven by hand, on a state of the declared size."""
    model = DamperModel.create(decl.name, SCALES, [0.0, 1.0])
    coeffs = model.coeffs()
    t, x, v = sine(0.01, 2.0, cycles=1.5, points_per_cycle=200)
    u = 0.5 + 0.5 * np.sin(2 * np.pi * 3.0 * t)
    state = kernels.make_state(decl.name)
    own = np.zeros(decl.state_size)
    for i in range(len(t)):
        dt = t[i] - t[i - 1] if i else 0.0
        force = kernels.step(state, coeffs, x[i], v[i], u[i], dt)
        if i == 0:
            own[:] = [1.0, x[0], v[0], u[0]] + [x[0] if s.init == "x" else 0.0 for s in decl.state]
        expected = decl.kernel(own, coeffs, own[S.X_PREV], own[S.V_PREV], x[i], v[i], u[i], dt)
        own[S.X_PREV], own[S.V_PREV], own[S.U_EFF] = x[i], v[i], u[i]
        assert force == expected
        assert np.isfinite(force)
    np.testing.assert_array_equal(state, own)


def test_readme_coeffs_table_is_generated_from_the_declarations():
    text = README.read_text()
    assert model_registry.readme_with_tables(text) == text, (
        "identify/README.md is stale: run `python -m pzdrig.identify.model_registry --write`")
    for d in DECLARATIONS:
        assert f"| {d.name} | {len(d.params) - 1} | `{d.params[-1].name}` |" in text


def _viscous_linear(**kwargs) -> DamperModel:
    """c(u) = 1000 + 9000 u, f0 = 0: the force at constant v is linear in u_eff."""
    model = DamperModel.create("viscous", SCALES, [0.0, 1.0], dependence={"c": "linear"}, **kwargs)
    return model.with_values({"c[u=0]": 1000.0, "c[u=1]": 10000.0, "f0": 0.0})


def _u_eff(model: DamperModel, t: np.ndarray, u: np.ndarray, v: float = 0.1) -> np.ndarray:
    force = model.simulate(t, np.zeros_like(t), np.full_like(t, v), u)
    return (force / v - 1000.0) / 9000.0


def test_rate_limit_ramps_the_effective_input():
    """A step 0 -> 1 at t = 0.1 s with a rate limit of 20 /s: u_eff ramps by 20 x dt per step (50 ms to
    full), then holds; down again at t = 0.3 s. Rate limit 0 keeps the step (exactly as before)."""
    t = np.arange(500) * 1e-3
    u = np.where((t >= 0.1) & (t < 0.3), 1.0, 0.0)
    ramped = _u_eff(_viscous_linear(input_rate_limit_per_s=20.0), t, u)
    expected = np.clip(20.0 * (t - 0.099), 0.0, 1.0)
    expected[t >= 0.3] = np.clip(1.0 - 20.0 * (t[t >= 0.3] - 0.299), 0.0, 1.0)
    np.testing.assert_allclose(ramped, expected, atol=1e-9)
    assert np.max(np.abs(np.diff(ramped))) <= 20.0 * 1e-3 + 1e-12
    np.testing.assert_allclose(_u_eff(_viscous_linear(), t, u), u, atol=1e-12)
    plain = _viscous_linear()
    coeffs = plain.coeffs()
    assert coeffs[H.INPUT_RATE_LIMIT_PER_S] == 0.0


def test_rate_limit_after_the_lag():
    """Lag tau = 10 ms, then the rate limit: the lagged step's initial slope 1/tau = 100 /s is cut to
    30 /s; once the lag's slope falls below the limit u_eff follows the lag from where it is."""
    t = np.arange(300) * 1e-3
    u = np.where(t >= 0.05, 1.0, 0.0)
    u_eff = _u_eff(_viscous_linear(input_lag_s=0.01, input_rate_limit_per_s=30.0), t, u)
    ref = 0.0
    for i in range(1, len(t)):
        lagged = ref + (u[i] - ref) * (1.0 - np.exp(-1e-3 / 0.01))
        ref = min(max(lagged, ref - 0.03), ref + 0.03)
        assert u_eff[i] == pytest.approx(ref, abs=1e-9)
    assert np.max(np.diff(u_eff)) == pytest.approx(0.03, rel=1e-6)
    assert u_eff[-1] == pytest.approx(1.0, abs=1e-3)


def test_input_dynamics_as_fit_variables():
    model = DamperModel.create("viscous", SCALES, [0.0, 2.0], free_inputs=("input_lag_s", "input_rate_limit_per_s"))
    names = [p.name for p in model.free_params()]
    assert names[-2:] == ["input_lag_s", "input_rate_limit_per_s"]
    rate = next(p for p in model.free_params() if p.name == "input_rate_limit_per_s").spec
    assert rate.log and rate.lo == pytest.approx(0.2) and rate.hi == pytest.approx(2e4)  # input span 2
    values = {**model.values, "input_lag_s": 0.004, "input_rate_limit_per_s": 50.0}
    coeffs = model.coeffs(values)
    assert coeffs[H.INPUT_LAG_S] == 0.004 and coeffs[H.INPUT_RATE_LIMIT_PER_S] == 50.0
    fitted = model.with_values(values)
    assert fitted.input_lag_s == 0.004 and fitted.input_rate_limit_per_s == 50.0
    with pytest.raises(ValueError, match="not input dynamics"):
        DamperModel.create("viscous", SCALES, [0.0, 1.0], free_inputs=("c",))


def _doc(model: DamperModel, **extra) -> dict:
    return {"schema": "pzdrig.controller-model/1", "model": {"name": model.name, "coeffs": model.coeffs().tolist()},
            "c_min_n_s_per_m": 1000.0, "c_max_n_s_per_m": 10000.0, "u_at_c_min": 0.0, "u_at_c_max": 1.0,
            "input_lag_s": model.input_lag_s, "inverse_map": {"input": [0.0, 1.0], "c_eq_n_s_per_m": [1e3, 1e4]},
            **extra}


def test_export_carries_the_rate_limit_and_old_exports_load():
    t = np.arange(400) * 1e-3
    u = np.where(t >= 0.1, 1.0, 0.0)
    x, v = np.zeros_like(t), np.full_like(t, 0.1)
    limited = _viscous_linear(input_lag_s=0.005, input_rate_limit_per_s=20.0)
    new = controller_model_from_dict(_doc(limited, input_rate_limit_per_s=20.0))
    assert new.input_rate_limit_per_s == 20.0 and len(new.make_state()) == 4
    np.testing.assert_array_equal(new.force_trace(t, x, v, u), limited.simulate(t, x, v, u))
    # an export from before the rate limit: no field, coeffs[6] = 0 -> loads, no limit, same force
    old = _viscous_linear(input_lag_s=0.005)
    loaded = controller_model_from_dict(_doc(old))
    assert loaded.input_rate_limit_per_s == 0.0
    np.testing.assert_array_equal(loaded.force_trace(t, x, v, u), old.simulate(t, x, v, u))


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_lag_and_rate_limit_identified_with_the_rest(seed):
    """Viscous c(u) = 1000 + 9000 u with tau = 10 ms and a rate limit of 25 /s (a full swing takes
    40 ms; the lag shapes its last third), the input square-waving 0 <-> 1 every 0.35 s during a 1 Hz,
    10 mm sine, 1 % force noise: least squares over all free parameters of the model (c knots, f0, tau,
    rate) recovers both input parameters within 3 % and c within 1 % (seeds 3, 4, 5: tau 10.08 / 10.23
    / 10.27 ms, rate 24.99 / 25.16 / 25.11 /s)."""
    from scipy.optimize import least_squares

    truth = _viscous_linear(input_lag_s=0.01, input_rate_limit_per_s=25.0)
    t = np.arange(3000) * 1e-3
    x, v = 0.01 * np.sin(2 * np.pi * t), 0.01 * 2 * np.pi * np.cos(2 * np.pi * t)
    u = (np.floor(t / 0.35) % 2).astype(float)
    force = truth.simulate(t, x, v, u)
    force = force + 0.01 * np.max(np.abs(force)) * np.random.default_rng(seed).standard_normal(len(t))
    model = DamperModel.create("viscous", SCALES, [0.0, 1.0], dependence={"c": "linear"},
                               free_inputs=("input_lag_s", "input_rate_limit_per_s"))
    free = model.free_params()

    def values(z):
        return {p.name: p.spec.lo * (p.spec.hi / p.spec.lo) ** zi if p.spec.log else p.spec.lo + zi * (p.spec.hi - p.spec.lo)
                for p, zi in zip(free, z, strict=True)}

    def unit(vals):
        return np.array([np.log(vals[p.name] / p.spec.lo) / np.log(p.spec.hi / p.spec.lo) if p.spec.log
                         else (vals[p.name] - p.spec.lo) / (p.spec.hi - p.spec.lo) for p in free])

    def residual(z):
        return (model.simulate(t, x, v, u, values(z)) - force) / np.max(np.abs(force))

    sol = least_squares(residual, unit(model.values), bounds=(0.0, 1.0), x_scale="jac")
    fitted = model.with_values(values(sol.x))
    assert fitted.input_lag_s == pytest.approx(0.01, rel=0.03)
    assert fitted.input_rate_limit_per_s == pytest.approx(25.0, rel=0.03)
    assert fitted.values["c[u=0]"] == pytest.approx(1000.0, rel=0.01)
    assert fitted.values["c[u=1]"] == pytest.approx(10000.0, rel=0.01)


def test_an_export_written_before_the_declarations_runs_bit_identically():
    """A spencer export written (and run) by the code before issue 12 (commit 8d2d377: input lag 4 ms,
    no rate-limit field): it loads, its state is spencer's, and both the controller path (force_trace
    on the exported coeffs) and the predict path (the model rebuilt from the document) give exactly the
    forces that code gave."""
    import json

    from pzdrig.identify.export import load_controller_model, model_from_export

    folder = Path(__file__).with_name("old_exports")
    model = load_controller_model(folder / "spencer_before_issue12.json")
    expected = np.array(json.loads((folder / "spencer_before_issue12.forces.json").read_text())["force_n"])
    t = np.arange(len(expected)) * 1e-3
    x, v = 0.01 * np.sin(2 * np.pi * 1.3 * t), 0.01 * 2 * np.pi * 1.3 * np.cos(2 * np.pi * 1.3 * t)
    u = (np.floor(t / 0.2) % 2).astype(float)
    assert model.input_lag_s == 0.004 and model.input_rate_limit_per_s == 0.0
    assert len(model.make_state()) == 6
    np.testing.assert_array_equal(model.force_trace(t, x, v, u), expected)
    np.testing.assert_array_equal(model_from_export(model.document).simulate(t, x, v, u), expected)
