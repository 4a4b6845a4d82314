"""A real ``pzdrig serve --sim`` (uvicorn, in-process simulated rig) in a data dir, an operator token,
a sequence built from a template over the REST API and run to completion (``bench/identify_dynamic.py``).

    with sim_service(data_dir) as api:               # the server is always stopped on exit
        run = run_template(api, "dynamic-identification", fields, timeout_s=900)
        run["run_dir"], run["docs"], run["wall_s"]
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from pzdrig.rig.sim import launcher  # noqa: E402

from tests.service.live import PZDRIG, add_user, free_port  # noqa: E402

TERMINAL = {"completed", "aborted", "failed", "interrupted"}


class RunFailed(RuntimeError):
    """A run that ended in another state than ``completed`` (the message names state and reason)."""


@dataclass
class SimService:
    process: subprocess.Popen
    client: httpx.Client
    data_dir: Path
    log_path: Path


@contextlib.contextmanager
def sim_service(data_dir: Path, startup_timeout_s: float = 90.0) -> Iterator[SimService]:
    """``pzdrig serve --sim`` on a free 127.0.0.1 port with ``data_dir``; a new operator's token."""
    data_dir.mkdir(parents=True, exist_ok=True)
    token = add_user(data_dir, f"bench-{os.getpid()}-{int(time.time())}", "operator")  # a reused data dir too
    port = free_port()
    log_path = data_dir / f"serve-{port}.log"
    with open(log_path, "w") as log:
        process = subprocess.Popen([*PZDRIG, "serve", "--sim", "--host", "127.0.0.1", "--port", str(port),
                                    "--data-dir", str(data_dir)], stdout=log, stderr=subprocess.STDOUT)
        try:
            base = f"http://127.0.0.1:{port}"
            _wait_healthy(process, base, log_path, startup_timeout_s)
            with httpx.Client(base_url=f"{base}/api/v1", timeout=30,
                              headers={"Authorization": f"Bearer {token}"}) as client:
                yield SimService(process, client, data_dir, log_path)
        finally:
            launcher.terminate(process, 20.0)


def _wait_healthy(process: subprocess.Popen, base: str, log_path: Path, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        if process.poll() is not None:
            raise RuntimeError(f"pzdrig serve --sim exited {process.returncode}: {log_path.read_text()[-2000:]}")
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(f"{base}/api/v1/health", timeout=1).status_code == 200:
                return
        if time.monotonic() > deadline:
            raise RuntimeError(f"pzdrig serve --sim did not answer /health within {timeout_s} s: "
                               f"{log_path.read_text()[-2000:]}")
        time.sleep(0.2)


def _ok(response: httpx.Response, what: str) -> dict:
    if response.status_code >= 300:
        raise RunFailed(f"{what}: HTTP {response.status_code} {response.text[:500]}")
    return response.json()


def run_template(api: SimService, template: str, fields: dict, timeout_s: float = 1200.0,
                 progress_every_s: float = 30.0) -> dict:
    """Build ``template`` with ``fields`` (POST /sequences/templates/{template}), POST /runs, wait until
    terminal; RunFailed unless ``completed`` (the run is aborted on a timeout). Returns the sequence,
    run id, run directory, documents and the wall time of the run (s)."""
    listed = _ok(api.client.get("/sequences/templates"), "GET /sequences/templates")
    names = [t.get("name") for t in listed] if isinstance(listed, list) else list(listed)
    if template not in names:
        raise RunFailed(f"template {template!r} not listed by GET /sequences/templates ({names})")
    sequence = _ok(api.client.post(f"/sequences/templates/{template}", json=fields), f"template {template}")
    run_id = _ok(api.client.post("/runs", json={"sequence": sequence}), "POST /runs")["id"]
    t0 = time.monotonic()
    last = t0
    while True:
        view = _ok(api.client.get(f"/runs/{run_id}"), f"GET /runs/{run_id}")
        if view["state"] in TERMINAL:
            break
        now = time.monotonic()
        if now - t0 > timeout_s:
            api.client.post(f"/runs/{run_id}/abort", json={"reason": "bench timeout"})
            raise RunFailed(f"run {run_id} still {view['state']} after {timeout_s:.0f} s (aborted)")
        if now - last >= progress_every_s:
            last = now
            print(f"  run {run_id}: {view['state']} step {view.get('step')} ({now - t0:.0f} s)", flush=True)
        time.sleep(0.5)
    wall = time.monotonic() - t0
    if view["state"] != "completed":
        raise RunFailed(f"run {run_id} ended {view['state']}: {view.get('reason')}")
    docs = _ok(api.client.get(f"/runs/{run_id}/documents"), "documents")
    return {"sequence": sequence, "run_id": run_id, "run_dir": api.data_dir / "runs" / run_id, "docs": docs,
            "wall_s": wall}
