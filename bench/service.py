"""Capture-service benchmark: real `pzdrig serve` (uvicorn) against the standalone `pzdrig sim-rig`
over socketcand + pty, one 5 kHz capture.

Measures GET /api/v1/runs/{id} latency at 50 requests/s during the capture (p50/p99), end-to-end
dropped samples (expected rate x duration vs recorded, counter gaps) and the service's RSS over
the capture, the longest heartbeat interval (sent by the heartbeat process, ``can_link.heartbeat_mode``)
and the load average, then POST /rig/estop round trips on running captures. Goals: p99 <= 20 ms,
0 dropped, RSS flat, heartbeat <= 40 ms.

    python bench/service.py [--minutes 10] [--rate-hz 5000] [--request-rate 50] [--sim-rt-priority N]

Prints figures, ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench.live_service import (  # noqa: E402
    TERMINAL,
    add_rt_priority_options,
    capture_sequence,
    live_service,
    load_average,
    percentile,
    rss_mb,
    sample_count,
    start_run,
)


def measure_estop(client: httpx.Client, count: int) -> list[float]:
    """POST /rig/estop round trips during a running capture (the ESTOP frame is sent inside the request)."""
    round_trips_ms = []
    for _ in range(count):
        client.post("/api/v1/rig/reset")
        sequence = {"name": "estop", "sample_rate_hz": 1000,
                    "steps": [{"voltage_v": 50.0, "warmup_cycles": 0, "cycles": 20,
                               "excitation": {"frequency_hz": 1.0, "amplitude_mm": 5.0}}]}
        run_id = client.post("/api/v1/runs", json={"sequence": sequence}).json()["id"]
        deadline = time.monotonic() + 20
        while client.get(f"/api/v1/runs/{run_id}").json()["samples"] < 200 and time.monotonic() < deadline:
            time.sleep(0.05)
        started = time.perf_counter()
        client.post("/api/v1/rig/estop", json={"reason": "bench"})
        round_trips_ms.append((time.perf_counter() - started) * 1e3)
        while client.get(f"/api/v1/runs/{run_id}").json()["state"] not in TERMINAL:
            time.sleep(0.05)
    client.post("/api/v1/rig/reset")
    return round_trips_ms


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="capture length, min (default 10)")
    parser.add_argument("--rate-hz", type=float, default=5000.0)
    parser.add_argument("--request-rate", type=float, default=50.0, help="GET /runs/{id} per second")
    parser.add_argument("--frequency-hz", type=float, default=1.0)
    parser.add_argument("--estops", type=int, default=5, help="e-stop round trips measured after the capture")
    add_rt_priority_options(parser)
    args = parser.parse_args(argv)
    sequence, expected_samples = capture_sequence("bench 5 kHz", args.minutes, args.rate_hz, args.frequency_hz)
    load_start = load_average()
    with live_service(sim_rt_priority=args.sim_rt_priority,
                      serve_rt_priority=args.serve_rt_priority) as live:
        server, client = live.server, live.client
        run_id = start_run(client, sequence)
        latencies_ms: list[float] = []
        rss: list[tuple[float, float]] = []
        period = 1.0 / args.request_rate
        next_request = time.monotonic()
        next_rss = 0.0
        t0 = time.monotonic()
        state = "queued"
        while state not in TERMINAL:
            now = time.monotonic()
            if now >= next_rss:
                rss.append((now - t0, rss_mb(server.process.pid)))
                next_rss = now + 5.0
            started = time.perf_counter()
            view = client.get(f"/api/v1/runs/{run_id}").json()
            if view["state"] == "running":
                latencies_ms.append((time.perf_counter() - started) * 1e3)
            state = view["state"]
            next_request += period
            time.sleep(max(0.0, next_request - time.monotonic()))
        rss.append((time.monotonic() - t0, rss_mb(server.process.pid)))
        docs = client.get(f"/api/v1/runs/{run_id}/documents").json()
        rig_status = client.get("/api/v1/rig/status").json()
        heartbeat_max_s = rig_status.get("heartbeat_max_interval_s")
        heartbeat_mode = rig_status.get("can_link", {}).get("heartbeat_mode")
        load_end = load_average()
        estop_ms = measure_estop(client, args.estops)
    counts = sample_count(docs, expected_samples)
    recorded = counts["recorded_samples"]
    duration_s = sum((step.get("last_time_s") or 0) - (step.get("first_time_s") or 0) + 1 / args.rate_hz
                     for step in docs.get("steps") or [])
    running_rss = [value for t, value in rss if t > 0.2 * rss[-1][0]] or [rss[-1][1]]
    result = {
        "bench": "service", "state": state, "reason": view.get("reason"), "sample_rate_hz": args.rate_hz,
        "capture_s": round(duration_s, 3), "requests": len(latencies_ms),
        "get_run_p50_ms": round(statistics.median(latencies_ms), 3) if latencies_ms else None,
        "get_run_p99_ms": round(percentile(latencies_ms, 0.99), 3) if latencies_ms else None,
        **counts,
        "rss_start_mb": round(running_rss[0], 1), "rss_end_mb": round(running_rss[-1], 1),
        "rss_max_mb": round(max(v for _, v in rss), 1),
        "rss_growth_mb": round(running_rss[-1] - running_rss[0], 1),
        "heartbeat_max_interval_ms": round(heartbeat_max_s * 1e3, 1) if heartbeat_max_s else None,
        "heartbeat_mode": heartbeat_mode, "sim_rt_priority": args.sim_rt_priority,
        "serve_rt_priority": args.serve_rt_priority,
        "load_average_start": load_start, "load_average_end": load_end,
        "estop_round_trip_p50_ms": round(statistics.median(estop_ms), 3) if estop_ms else None,
        "estop_round_trip_max_ms": round(max(estop_ms), 3) if estop_ms else None,
    }
    print(f"capture: {state} ({result['reason']}), {result['capture_s']} s at {args.rate_hz:g} Hz")
    print(f"GET /runs/{{id}} at {args.request_rate:g}/s: p50 {result['get_run_p50_ms']} ms, "
          f"p99 {result['get_run_p99_ms']} ms over {len(latencies_ms)} requests (goal p99 <= 20 ms)")
    print(f"samples: expected {expected_samples}, recorded {recorded}, dropped {result['dropped_samples']}, "
          f"counter gaps {result['counter_gaps']} (goal 0)")
    print(f"service RSS: {result['rss_start_mb']} MB at 20 % -> {result['rss_end_mb']} MB at end "
          f"(max {result['rss_max_mb']} MB; goal flat)")
    print(f"longest heartbeat interval in the service: {result['heartbeat_max_interval_ms']} ms "
          f"({heartbeat_mode}; rig trips at 100 ms)")
    print(f"load average (1/5/15 min) at start {load_start}, at end of the capture {load_end}")
    print(f"POST /rig/estop round trip (ESTOP frame sent before the answer): p50 "
          f"{result['estop_round_trip_p50_ms']} ms, max {result['estop_round_trip_max_ms']} ms")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
