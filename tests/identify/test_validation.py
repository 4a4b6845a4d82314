"""Held-out validation, cross-validation by whole amplitude/frequency, model comparison, quality warnings."""

from __future__ import annotations

import numpy as np
from id_synth import SCALES, synthetic_tests
from pzdrig.identify.dataset import TestRecord
from pzdrig.identify.models import DamperModel
from pzdrig.identify.preprocess import prepare
from pzdrig.identify.quality import check_raw_record
from pzdrig.identify.validation import compare_models, cross_validate, default_holdout, split

CONDITIONS = [(u, amp, freq) for u in (0.0, 1.0) for amp, freq in ((0.01, 1.0), (0.01, 2.0), (0.005, 3.0))]


def _bingham_tests():
    model = DamperModel.create("bingham", SCALES, [0.0, 1.0], dependence={"fc": "linear", "c0": "linear"})
    model.values = {"fc[u=0]": 50.0, "fc[u=1]": 400.0, "c0[u=0]": 1000.0, "c0[u=1]": 3000.0, "f0": 5.0}
    return [prepare(TestRecord(name=n, time_s=t, displacement_m=x, velocity_m_s=v, force_n=f, input_u=u,
                               amplitude_m=a, frequency_hz=fr, source=n))
            for n, t, x, v, f, u, a, fr in synthetic_tests(model, CONDITIONS, noise_frac=0.01, seed=5, cycles=3.2)]


def test_cross_validation_and_comparison_on_known_model():
    tests = _bingham_tests()
    train, held = split(tests, "frequency", 2.0)
    assert len(held) == 2 and all(t.nominal_frequency_hz == 2.0 for t in held) and len(train) == 4
    assert default_holdout(tests) == ("frequency", 2.0)
    folds = cross_validate("bingham", tests, "frequency", seed=0, de_maxiter=10)
    assert [f.held_out for f in folds] == [1.0, 2.0, 3.0]
    for fold in folds:  # the true model family predicts held-out frequencies to the noise level
        assert fold.mean["one_cycle_rmse_over_max"] < 0.03
    one_out = cross_validate("bingham", tests, "test", seed=0, de_maxiter=10)
    assert [f.held_out for f in one_out] == [t.name for t in tests]
    for fold, test in zip(one_out, tests, strict=True):
        assert [r["test"] for r in fold.per_test] == [test.name] and test.name not in fold.train_tests
        assert len(fold.train_tests) == len(tests) - 1 and fold.mean["one_cycle_rmse_over_max"] < 0.03
    ranked = compare_models(tests, seed=0, models=("viscous", "bingham"), holdout=("frequency", 2.0), de_maxiter=10)
    assert [c.model for c in ranked] == ["bingham", "viscous"]
    assert ranked[0].fit.bic < ranked[1].fit.bic
    assert ranked[0].heldout_mean["one_cycle_rmse_over_max"] < ranked[1].heldout_mean["one_cycle_rmse_over_max"]


def test_gap_and_clipping_warnings():
    t = np.arange(2000) * 1e-3
    t[1000:] += 0.05  # a 50 ms gap
    x = 0.01 * np.sin(2 * np.pi * 2 * t)
    f = np.clip(3000 * np.gradient(x, t), -100.0, 100.0)  # clipped force
    rec = TestRecord(name="gappy", time_s=t, displacement_m=x, velocity_m_s=None, force_n=f,
                     input_u=np.zeros_like(t), source="gappy.csv")
    warnings = check_raw_record(rec)
    assert any("sampling gaps in 'time'" in w and "gappy.csv" in w for w in warnings)
    assert any("column 'force' looks clipped" in w for w in warnings)


def test_fit_is_deterministic_for_a_seed():
    from pzdrig.identify.fitting import fit

    tests = _bingham_tests()
    a = fit("tanh", tests, seed=11, de_maxiter=8)
    b = fit("tanh", tests, seed=11, de_maxiter=8)
    assert [e.value for e in a.estimates] == [e.value for e in b.estimates]
    assert [e.stderr for e in a.estimates] == [e.stderr for e in b.estimates]


def test_negative_fitted_stiffness_is_flagged():
    """tanh keeps a signed stiffness k; a negative fitted one is warned about in the report (and export)."""
    from pzdrig.identify.fitting import fit

    model = DamperModel.create("tanh", SCALES, [1.0], dependence={})
    model.values = {"c": 800.0, "k": -3000.0, "alpha": 400.0, "beta": 80.0, "delta": 0.0, "f0": 0.0}
    tests = [prepare(TestRecord(name=n, time_s=t, displacement_m=x, velocity_m_s=v, force_n=f, input_u=u,
                                amplitude_m=a, frequency_hz=fr, source=n))
             for n, t, x, v, f, u, a, fr in synthetic_tests(model, [(1.0, 0.01, 1.0), (1.0, 0.005, 3.0)],
                                                            noise_frac=0.01, seed=2, cycles=3.2)]
    result = fit("tanh", tests, seed=0, dependence={}, de_maxiter=15)
    k = next(e for e in result.estimates if e.name == "k")
    assert k.value < 0
    assert any("negative stiffness" in w and "k " in w for w in result.warnings)
