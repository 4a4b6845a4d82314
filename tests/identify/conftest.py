"""Fixtures of the identify tests (helpers live in id_synth.py)."""

from __future__ import annotations

import pytest
from id_synth import SCALES
from pzdrig.identify.models import DamperModel


@pytest.fixture
def viscous_linear_model() -> DamperModel:
    """c(u) = 2000 + 8000 u N*s/m (linear), f0 = 5 N, inputs 0..1."""
    model = DamperModel.create("viscous", SCALES, [0.0, 1.0], dependence={"c": "linear"})
    model.values = {"c[u=0]": 2000.0, "c[u=1]": 10000.0, "f0": 5.0}
    return model
