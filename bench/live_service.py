"""Shared pieces of the service benchmarks (``bench/service.py``, ``bench/soak.py``): a real
``pzdrig serve`` against the standalone ``pzdrig sim-rig`` (socketcand + pty), a long capture
sequence, process figures from /proc, and the end-of-run sample count.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.service.live import ServeProcess, SimRigProcess, add_user  # noqa: E402

TERMINAL = {"completed", "aborted", "failed", "interrupted"}
MAX_CYCLES_PER_STEP = 4000
"""A step's recorded cycles are limited to 4000 (sequence schema; the wire allows 4095)."""
CLOCK_TICKS_S = os.sysconf("SC_CLK_TCK")


@dataclass
class LiveService:
    """A running ``pzdrig serve`` on a standalone sim rig, with an operator's HTTP client."""

    server: ServeProcess
    sim: SimRigProcess
    client: httpx.Client
    data_dir: Path


@contextlib.contextmanager
def live_service(env: dict[str, str] | None = None, sim_rt_priority: int = 0,
                 serve_rt_priority: int = 0) -> Iterator[LiveService]:
    """Start sim-rig + serve in a temporary data dir; stop both (and the client) on exit.
    ``sim_rt_priority`` > 0: the simulated rig under SCHED_FIFO (``rig.sim.launcher``), standing in for
    a rig controller with a CPU of its own; ``serve_rt_priority`` > 0: ``pzdrig serve`` too, standing in
    for a host that runs nothing else. Both only for benchmarks on a machine shared with other jobs."""
    with tempfile.TemporaryDirectory(prefix="pzdrig-bench-service-") as tmp:
        data_dir = Path(tmp)
        sim = SimRigProcess(rt_priority=sim_rt_priority)
        try:
            config = data_dir / "pzdrig.toml"
            config.write_text(sim.rig_toml())
            token = add_user(data_dir, "bench", "operator")
            server = ServeProcess(data_dir, config, extra_env=env, rt_priority=serve_rt_priority)
            try:
                client = httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {token}"},
                                      timeout=10)
                with client:
                    yield LiveService(server, sim, client, data_dir)
            finally:
                server.stop()
        finally:
            sim.stop()


def capture_sequence(name: str, minutes: float, rate_hz: float, frequency_hz: float = 1.0,
                     voltage_v: float = 75.0, amplitude_mm: float = 10.0) -> tuple[dict, int]:
    """One capture of ``minutes`` at ``rate_hz``: steps of at most MAX_CYCLES_PER_STEP cycles, no
    warm-up. Returns (sequence, expected recorded samples)."""
    cycles = max(1, int(round(minutes * 60 * frequency_hz)))
    steps = []
    while cycles > 0:
        step_cycles = min(cycles, MAX_CYCLES_PER_STEP)
        steps.append({"voltage_v": voltage_v, "warmup_cycles": 0, "cycles": step_cycles,
                      "excitation": {"frequency_hz": frequency_hz, "amplitude_mm": amplitude_mm}})
        cycles -= step_cycles
    expected = sum(int(round(step["cycles"] * rate_hz / frequency_hz)) for step in steps)
    return {"name": name, "sample_rate_hz": rate_hz, "steps": steps}, expected


def start_run(client: httpx.Client, sequence: dict) -> str:
    response = client.post("/api/v1/runs", json={"sequence": sequence})
    response.raise_for_status()
    return response.json()["id"]


def sample_count(docs: dict, expected: int) -> dict:
    """Recorded, dropped (expected - recorded + counter-gap samples) and gaps from a run's documents."""
    stop = docs.get("stop") or {}
    recorded = int(stop.get("num_samples", 0) or 0)
    missing = int(stop.get("missing_samples", 0) or 0)
    return {"expected_samples": expected, "recorded_samples": recorded,
            "dropped_samples": expected - recorded + missing, "counter_gaps": stop.get("counter_gaps")}


def rss_mb(pid: int) -> float:
    """Resident set size of a process, MB (NaN once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def cpu_time_s(pid: int) -> float:
    """User + system CPU time of a process so far, s (NaN once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS_S  # utime, stime (fields 14, 15)


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q * (len(ordered) - 1))))]


def add_rt_priority_options(parser) -> None:
    """``--sim-rt-priority``, ``--serve-rt-priority`` (default off). Measured at load average 10: with
    both on, 3 soak attempts still failed within 0.6-2.5 min (twice AMPLIFIER_LOST: a SCHED_FIFO
    process that keeps a CPU busy also holds off the kernel's normally scheduled pty work)."""
    parser.add_argument("--sim-rt-priority", type=int, default=0,
                        help="run the simulated rig under SCHED_FIFO at this priority (0 = normal; needs root or "
                             "ulimit -r): on a shared machine, as its own controller hardware would be")
    parser.add_argument("--serve-rt-priority", type=int, default=0,
                        help="run pzdrig serve under SCHED_FIFO at this priority (0 = normal): a shared machine "
                             "standing in for a quiet host")


def load_average() -> list[float]:
    """1, 5 and 15 min load average (the 2 cores are shared: record it with every figure)."""
    return [round(value, 2) for value in os.getloadavg()]
