"""Real processes for system tests: the standalone sim rig and ``pzdrig serve`` under uvicorn."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
from pzdrig.rig.sim import launcher

PZDRIG = [sys.executable, "-m", "pzdrig.cli"]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class SimRigProcess(launcher.SimRigProcess):
    """``pzdrig sim-rig --port 0`` (rig.sim.launcher) plus the service config and control requests."""

    def rig_toml(self) -> str:
        cand = self.endpoints["socketcand"]
        return (f'[rig]\namplifier_url = "{self.endpoints["amplifier_pty"]}"\n'
                f'[rig.can]\ninterface = "socketcand"\nchannel = "{cand["channel"]}"\n'
                f'[rig.can.extra]\nhost = "{cand["host"]}"\nport = {cand["port"]}\n')

    def control(self, request: dict) -> dict:
        control = self.endpoints["control"]
        with socket.create_connection((control["host"], control["port"]), timeout=5) as sock:
            sock.sendall((json.dumps(request) + "\n").encode())
            return json.loads(sock.makefile().readline())


class ServeProcess:
    """``pzdrig serve`` on a free port with the given data dir and config (``rt_priority`` > 0: under
    SCHED_FIFO, for benchmarks on a shared machine; needs root or ``ulimit -r``)."""

    def __init__(self, data_dir: Path, config: Path, extra_env: dict[str, str] | None = None,
                 startup_timeout_s: float = 60.0, rt_priority: int = 0) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = open(data_dir / f"serve-{self.port}.log", "w")  # noqa: SIM115
        env = {**os.environ, "PZDRIG_FLUSH_PERIOD_S": "0.25", **(extra_env or {})}
        self.process = subprocess.Popen([*PZDRIG, "serve", "--data-dir", str(data_dir), "--config", str(config),
                                         "--port", str(self.port)], stdout=self.log, stderr=subprocess.STDOUT,
                                        env=env, preexec_fn=realtime(rt_priority) if rt_priority > 0 else None)
        self.log_path = data_dir / f"serve-{self.port}.log"
        try:
            self._wait_healthy(timeout_s=startup_timeout_s)
        except BaseException:
            self.kill9()  # never leave a half-started server behind
            raise

    def _wait_healthy(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            if self.process.poll() is not None:
                raise RuntimeError(f"pzdrig serve exited {self.process.returncode}: {self.log_path.read_text()}")
            try:
                if httpx.get(f"{self.url}/api/v1/health", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"pzdrig serve did not answer /api/v1/health within {timeout_s} s; log: "
                                   f"{self.log_path.read_text()[-2000:]}")
            time.sleep(0.2)

    def kill9(self) -> None:
        if self.process.poll() is None:
            os.kill(self.process.pid, signal.SIGKILL)
        self.process.wait()
        self.log.close()

    def stop(self) -> None:
        launcher.terminate(self.process, 20.0)
        self.log.close()


def realtime(priority: int):
    """A ``preexec_fn`` that puts the child under SCHED_FIFO at ``priority``."""
    return lambda: os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))


def add_user(data_dir: Path, name: str, role: str) -> str:
    out = subprocess.run([*PZDRIG, "users", "add", name, "--role", role, "--data-dir", str(data_dir)],
                         check=True, capture_output=True, text=True).stdout
    return out.strip().splitlines()[-1]
