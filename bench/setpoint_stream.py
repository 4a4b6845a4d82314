"""Setpoint-stream benchmark: a streamed sine played while SAMPLE + SAMPLE_MONITOR come at the sample rate.

Modes: ``virtual`` (in-process SimulatedRig) and ``socketcand`` (``pzdrig sim-rig`` as a subprocess).
Reports points sent/played, counter and monitor gaps, faults, reader-thread CPU per second of run,
the sim's real-time factor (virtual mode) and one JSON line per mode. Short by default (3 s).

    python bench/setpoint_stream.py [--duration 3] [--rate 5000] [--point-period-us 200] [--modes virtual,socketcand]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pzdrig.rig.config import CanConfig, RigConfig, RigLimits  # noqa: E402
from pzdrig.rig.rig import Rig  # noqa: E402
from pzdrig.rig.sim.launcher import SimRigProcess  # noqa: E402
from pzdrig.rig.sim.simulated_rig import SimulatedRig  # noqa: E402

LIMITS = RigLimits(stale_sample_min_s=0.5, status_timeout_s=0.5)


def run(config: RigConfig, duration_s: float, rate_hz: float, period_s: float) -> dict:
    rig = Rig.from_config(config)
    rig.connect()
    try:
        counts = {"samples": 0, "nan": 0}

        def count(sample) -> None:
            counts["samples"] += 1
            if math.isnan(sample.stack_voltage_v):
                counts["nan"] += 1

        rig.add_sample_listener(count)
        rig.enable_hydraulics()
        time.sleep(0.3)
        t = np.arange(round(duration_s / period_s)) * period_s
        points = 0.004 * np.sin(2 * np.pi * 2.0 * t)
        cpu0, wall0, n0 = rig.reader_cpu_time_s, time.monotonic(), counts["samples"]
        rig.play_setpoints(points, period_s)
        while rig.setpoint_progress().state not in ("DONE", "FAULT") and time.monotonic() - wall0 < duration_s + 5:
            time.sleep(0.05)
        wall, cpu = time.monotonic() - wall0, rig.reader_cpu_time_s - cpu0
        progress = rig.setpoint_progress()
        return {"sample_rate_hz": rate_hz, "point_period_us": round(period_s * 1e6), "wall_s": round(wall, 2),
                "state": progress.state, "points_total": progress.points_total, "points_sent": progress.points_sent,
                "points_played": progress.points_played, "samples": counts["samples"] - n0,
                "samples_without_monitor": counts["nan"], "counter_gaps": rig.interlocks.frames_missing,
                "monitor_gaps": rig.link_health()["monitor_gaps"], "faults": [f"{f.code}: {f.reason}" for f in rig.faults],
                "reader_cpu_s_per_s": round(cpu / wall, 4)}
    finally:
        rig.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3.0)
    parser.add_argument("--rate", type=float, default=5000.0)
    parser.add_argument("--point-period-us", type=int, default=200)
    parser.add_argument("--modes", default="virtual,socketcand")
    args = parser.parse_args()
    period_s = args.point_period_us * 1e-6
    for mode in args.modes.split(","):
        if mode == "virtual":
            with SimulatedRig(seed=1) as sim:
                result = run(sim.rig_config(sample_rate_hz=args.rate, limits=LIMITS), args.duration, args.rate, period_s)
                result["sim_realtime_factor"] = sim.truth()["realtime_factor"]
        else:
            sim_process = SimRigProcess(seed=1)
            try:
                cand = sim_process.endpoints["socketcand"]
                config = RigConfig(can=CanConfig(interface="socketcand", channel=cand["channel"],
                                                 extra={"host": cand["host"], "port": cand["port"], "tcp_tune": True}),
                                   amplifier_url=sim_process.endpoints["amplifier_pty"], sample_rate_hz=args.rate,
                                   limits=LIMITS)
                result = run(config, args.duration, args.rate, period_s)
            finally:
                sim_process.stop()
        print(json.dumps({"mode": mode, **result}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
