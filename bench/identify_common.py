"""Paths and the headline metric shared by bench/identify.py and its parts (identify_baseline,
identify_sample_logs); no imports beyond the standard library (the baseline sets OpenBLAS threads first)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = ROOT.parent / "shared" / "datasets" / "utfsm-mr-damper" / "manifest.toml"
SAMPLE_LOGS = ROOT / "sample_logs"
KEY = "one_cycle_rmse_over_max"
