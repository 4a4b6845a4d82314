"""Fixtures: the service app on the in-process simulated rig (real threads, real files)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import pytest

ROLES = ("viewer", "operator", "engineer", "admin")
TERMINAL = {"completed", "aborted", "failed", "interrupted"}


def short_sequence(steps: int = 2, frequency_hz: float = 2.0, cycles: int = 2, warmup_cycles: int = 1,
                   sample_rate_hz: float = 500.0, amplitude_mm: float = 10.0, first_voltage_v: float = 0.0,
                   voltage_step_v: float = 60.0) -> dict:
    return {"name": "test", "damper_id": "pzd-sim", "sample_rate_hz": sample_rate_hz,
            "steps": [{"voltage_v": first_voltage_v + voltage_step_v * i, "warmup_cycles": warmup_cycles,
                       "cycles": cycles, "excitation": {"kind": "sine", "frequency_hz": frequency_hz,
                                                        "amplitude_mm": amplitude_mm}}
                      for i in range(steps)]}


class Api:
    """A TestClient with one token per role."""

    def __init__(self, client, tokens: dict[str, str], service) -> None:
        self.client = client
        self.tokens = tokens
        self.service = service

    def headers(self, role: str | None) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.tokens[role]}"} if role else {}

    def get(self, path: str, role: str | None = "viewer", **kwargs):
        return self.client.get(f"/api/v1{path}", headers=self.headers(role), **kwargs)

    def post(self, path: str, role: str | None = "operator", **kwargs):
        return self.client.post(f"/api/v1{path}", headers=self.headers(role), **kwargs)

    def wait_state(self, run_id: str, states: set[str], timeout_s: float = 30.0) -> dict:
        deadline = time.monotonic() + timeout_s
        while True:
            view = self.get(f"/runs/{run_id}").json()
            if view["state"] in states:
                return view
            if time.monotonic() > deadline:
                raise AssertionError(f"run {run_id} still {view['state']} after {timeout_s} s, wanted {states}")
            time.sleep(0.05)

    def wait(self, predicate, timeout_s: float = 30.0, what: str = "condition"):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            time.sleep(0.05)
        raise AssertionError(f"timed out waiting for {what}")

    def settle_idle(self) -> None:
        """Abort leftovers, clear the e-stop latch."""
        for run in self.get("/runs").json():
            if run["state"] not in TERMINAL:
                self.post(f"/runs/{run['id']}/abort")
                self.wait_state(run["id"], TERMINAL)
        self.post("/rig/reset")


@pytest.fixture(scope="session")
def sim_api(tmp_path_factory: pytest.TempPathFactory):
    from fastapi.testclient import TestClient
    from pzdrig.service.api.app import create_app
    from pzdrig.service.runtime import Service
    from pzdrig.service.settings import Settings

    data_dir: Path = tmp_path_factory.mktemp("service-data")
    # the role matrix presents hundreds of bad tokens from one client: the sign-in limit is tested on its own
    settings = Settings(data_dir=data_dir, sim=True, flush_period_s=0.25, auth_failure_limit=1_000_000)
    service = Service.build(settings)
    tokens = {role: service.db.add_user(f"user-{role}", role) for role in ROLES}
    app = create_app(service)
    with TestClient(app) as client:
        yield Api(client, tokens, service)


@pytest.fixture
def api(sim_api: Api) -> Api:
    sim_api.settle_idle()
    yield sim_api
    sim_api.settle_idle()


@pytest.fixture
def bench(tmp_path: Path):
    """The step-logic bench (``fake_rig.Bench``: real engine, fake rig and clock) on a RAM disk where there
    is one (real files, but an fsync costs nothing), else under tmp_path."""
    from tests.service.fake_rig import Bench

    shm = Path("/dev/shm")
    with tempfile.TemporaryDirectory(dir=shm if shm.is_dir() else tmp_path) as root:
        bench = Bench(Path(root))
        yield bench
        bench.close()
