"""The grey-box PZD model identified once per test process from short simulated-rig records (noise on)."""

from __future__ import annotations

from functools import cache

from pzdrig.identify.model_pzd import PzdModel, fit_pzd
from pzdrig.rig.sim import records as rec


@cache
def fitted_pzd() -> PzdModel:
    """``fit_pzd`` on ``identification_records(duration_s=3.0, seed=3, noise=True)`` (~19 000 samples)."""
    return fit_pzd(rec.identification_records(duration_s=3.0, seed=3, noise=True), max_nfev=200)
