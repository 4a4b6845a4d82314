"""Soak benchmark: one long 5 kHz capture on the standalone `pzdrig sim-rig` (socketcand + pty) under a
real `pzdrig serve`, with GET /rig/status and GET /runs/{id} polled at a fixed rate.

Every ``--report-s`` (60 s) it prints the service's RSS (MB) and CPU (% of a core over the interval),
the heartbeat process's RSS, samples recorded vs expected by the wall clock since the first sample,
counter gaps, the longest heartbeat interval so far, request latency p50/p99 and the load average.
At the end: RSS growth from 20 % of the run to the end (% and a linear-fit slope, MB/h), the CPU
trend (linear fit, %/h), dropped samples (expected - recorded + counter-gap samples), latency p99
and the heartbeat maximum. Goals (60 min): RSS growth <= 5 %, 0 dropped samples. A 60-minute
capture is within the service's sequence limit (6 h); steps hold at most 4000 cycles each.

    python bench/soak.py [--minutes 60] [--rate-hz 5000] [--poll-hz 10] [--report-s 60]

Prints figures, ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench.live_service import (  # noqa: E402
    TERMINAL,
    add_rt_priority_options,
    capture_sequence,
    cpu_time_s,
    live_service,
    load_average,
    percentile,
    rss_mb,
    sample_count,
    start_run,
)


def slope_per_hour(points: list[tuple[float, float]]) -> float:
    """Least-squares slope of (t_s, value) points, value per hour (NaN for fewer than 2 points)."""
    if len(points) < 2:
        return math.nan
    t, y = np.array(points).T
    return float(np.polyfit(t, y, 1)[0] * 3600.0)


def rounded(value: float, digits: int = 2) -> float | None:
    return None if value is None or not math.isfinite(value) else round(value, digits)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="capture length, min (default 60)")
    parser.add_argument("--rate-hz", type=float, default=5000.0)
    parser.add_argument("--frequency-hz", type=float, default=1.0)
    parser.add_argument("--poll-hz", type=float, default=10.0, help="GET /rig/status and GET /runs/{id}, each, per s")
    parser.add_argument("--report-s", type=float, default=60.0, help="interval between progress lines, s")
    add_rt_priority_options(parser)
    args = parser.parse_args(argv)
    sequence, expected = capture_sequence("soak", args.minutes, args.rate_hz, args.frequency_hz)
    print(f"soak: {args.minutes:g} min at {args.rate_hz:g} Hz ({len(sequence['steps'])} step(s), "
          f"{expected} samples), polling at {args.poll_hz:g}/s, sim-rig SCHED_FIFO priority "
          f"{args.sim_rt_priority or 'off'}, serve {args.serve_rt_priority or 'off'}, load average "
          f"{load_average()}", flush=True)
    latencies_ms: dict[str, list[float]] = {"run": [], "status": []}
    rss: list[tuple[float, float]] = []
    cpu: list[tuple[float, float]] = []
    lines = []
    with live_service(sim_rt_priority=args.sim_rt_priority,
                      serve_rt_priority=args.serve_rt_priority) as live:
        client, pid = live.client, live.server.process.pid
        run_id = start_run(client, sequence)
        t0 = time.monotonic()
        period = 1.0 / args.poll_hz
        next_poll, next_report = t0, t0 + args.report_s
        last_cpu = (t0, cpu_time_s(pid))
        first_sample_t: float | None = None
        window: dict[str, list[float]] = {"run": [], "status": []}
        state, view, status = "queued", {}, {}
        while state not in TERMINAL:
            for name, path in (("run", f"/api/v1/runs/{run_id}"), ("status", "/api/v1/rig/status")):
                started = time.perf_counter()
                body = client.get(path).json()
                elapsed_ms = (time.perf_counter() - started) * 1e3
                if name == "run":
                    view, state = body, body["state"]
                else:
                    status = body
                if state == "running":
                    window[name].append(elapsed_ms)
            now = time.monotonic()
            if first_sample_t is None and view.get("samples"):
                first_sample_t = now - view["samples"] / args.rate_hz
            if now >= next_report:
                cpu_now = cpu_time_s(pid)
                cpu_percent = 100.0 * (cpu_now - last_cpu[1]) / (now - last_cpu[0])
                last_cpu = (now, cpu_now)
                rss.append((now - t0, rss_mb(pid)))
                cpu.append((now - t0, cpu_percent))
                link = status.get("can_link") or {}
                recorded = int(view.get("samples") or 0)
                by_clock = int((now - first_sample_t) * args.rate_hz) if first_sample_t else 0
                gaps = sum(1 for f in status.get("faults", []) if f.get("code") == "COUNTER_GAP")
                both = window["run"] + window["status"]
                line = {"t_min": round((now - t0) / 60, 2), "rss_mb": round(rss[-1][1], 1),
                        "cpu_percent": round(cpu_percent, 1),
                        "heartbeat_rss_mb": rounded(rss_mb(link["heartbeat_pid"]), 1) if link.get("heartbeat_pid")
                        else None,
                        "samples_recorded": recorded, "samples_by_clock": by_clock, "counter_gaps": gaps,
                        "heartbeat_max_ms": rounded((status.get("heartbeat_max_interval_s") or math.nan) * 1e3, 1),
                        "latency_p50_ms": rounded(statistics.median(both), 2) if both else None,
                        "latency_p99_ms": rounded(percentile(both, 0.99), 2) if both else None,
                        "load_average": load_average()}
                lines.append(line)
                print(f"{line['t_min']:6.1f} min  RSS {line['rss_mb']} MB  CPU {line['cpu_percent']} %  "
                      f"hb RSS {line['heartbeat_rss_mb']} MB  samples {recorded} (clock {by_clock})  gaps {gaps}  "
                      f"hb max {line['heartbeat_max_ms']} ms  p50/p99 {line['latency_p50_ms']}/"
                      f"{line['latency_p99_ms']} ms  load {line['load_average']}", flush=True)
                for name in window:
                    latencies_ms[name] += window[name]
                window = {"run": [], "status": []}
                next_report += args.report_s
            next_poll += period
            time.sleep(max(0.0, next_poll - time.monotonic()))
        for name in window:
            latencies_ms[name] += window[name]
        rss.append((time.monotonic() - t0, rss_mb(pid)))
        docs = client.get(f"/api/v1/runs/{run_id}/documents").json()
        status = client.get("/api/v1/rig/status").json()
        load_end = load_average()
    counts = sample_count(docs, expected)
    duration_s = rss[-1][0]
    late_rss = [(t, v) for t, v in rss if t >= 0.2 * duration_s] or rss[-1:]
    late_cpu = [(t, v) for t, v in cpu if t >= 0.2 * duration_s]
    everything = latencies_ms["run"] + latencies_ms["status"]
    heartbeat_max_s = status.get("heartbeat_max_interval_s")
    result = {
        "bench": "soak", "minutes": args.minutes, "state": state, "reason": view.get("reason"),
        "sample_rate_hz": args.rate_hz, "poll_hz": args.poll_hz, "sim_rt_priority": args.sim_rt_priority,
        "serve_rt_priority": args.serve_rt_priority, **counts,
        "rss_20pct_mb": round(late_rss[0][1], 1), "rss_end_mb": round(late_rss[-1][1], 1),
        "rss_growth_percent": round(100.0 * (late_rss[-1][1] - late_rss[0][1]) / late_rss[0][1], 2),
        "rss_slope_mb_per_h": rounded(slope_per_hour(late_rss), 2),
        "cpu_percent_mean": rounded(statistics.fmean(v for _, v in late_cpu), 1) if late_cpu else None,
        "cpu_slope_percent_per_h": rounded(slope_per_hour(late_cpu), 2),
        "requests": len(everything),
        "latency_p50_ms": rounded(statistics.median(everything), 2) if everything else None,
        "latency_p99_ms": rounded(percentile(everything, 0.99), 2) if everything else None,
        "get_run_p99_ms": rounded(percentile(latencies_ms["run"], 0.99), 2) if latencies_ms["run"] else None,
        "rig_status_p99_ms": rounded(percentile(latencies_ms["status"], 0.99), 2) if latencies_ms["status"] else None,
        "heartbeat_max_interval_ms": rounded(heartbeat_max_s * 1e3, 1) if heartbeat_max_s else None,
        "heartbeat_mode": (status.get("can_link") or {}).get("heartbeat_mode"),
        "load_average_end": load_end,
        "load_average_max_1min": max((line["load_average"][0] for line in lines), default=None),
    }
    print(f"capture: {state} ({result['reason']})")
    print(f"samples: expected {expected}, recorded {counts['recorded_samples']}, dropped "
          f"{counts['dropped_samples']}, counter gaps {counts['counter_gaps']} (goal 0 dropped)")
    print(f"service RSS: {result['rss_20pct_mb']} MB at 20 % -> {result['rss_end_mb']} MB at end: "
          f"{result['rss_growth_percent']} %, slope {result['rss_slope_mb_per_h']} MB/h (goal <= 5 %)")
    print(f"service CPU: mean {result['cpu_percent_mean']} % of a core after 20 %, trend "
          f"{result['cpu_slope_percent_per_h']} %/h")
    print(f"latency over {len(everything)} requests: p50 {result['latency_p50_ms']} ms, p99 "
          f"{result['latency_p99_ms']} ms (GET /runs/{{id}} p99 {result['get_run_p99_ms']} ms, "
          f"GET /rig/status p99 {result['rig_status_p99_ms']} ms)")
    print(f"longest heartbeat interval: {result['heartbeat_max_interval_ms']} ms ({result['heartbeat_mode']})")
    print(f"load average at end {load_end}, highest 1-min value seen {result['load_average_max_1min']}")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
