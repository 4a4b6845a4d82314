"""Shared test fixtures."""

from __future__ import annotations

import gc
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DIR = REPO_ROOT.parent / "shared"
MR_DAMPER_DIR = SHARED_DIR / "datasets" / "utfsm-mr-damper"


def pytest_collection_finish(session: pytest.Session) -> None:
    """Move the heap that collection built (every test module's imports) out of the collector's reach,
    as the service does at start-up (``service.runtime.freeze_heap``). The tests' own rig hosts
    (``HostBus`` heartbeat threads, in-process ``Rig`` objects) run in this process: a full collection
    over that heap stopped every thread for 132 ms in a 5 kHz socketcand test, the heartbeat included,
    and the simulated rig's 100 ms watchdog tripped HEARTBEAT_LOST."""
    gc.collect()
    gc.freeze()


@pytest.fixture
def mr_damper_manifest() -> Path:
    """Manifest of the real UTFSM MR-damper tests in ../shared; skips when ../shared is absent."""
    manifest = MR_DAMPER_DIR / "manifest.toml"
    if not manifest.is_file():
        pytest.skip(f"real MR-damper data not available: {manifest} is absent (../shared is not checked out)")
    return manifest
