"""Acquisition benchmark: SAMPLE stream at 5 kHz through the full host stack, against the simulated rig.

Modes: ``virtual`` (in-process SimulatedRig on a python-can virtual bus) and ``socketcand``
(``pzdrig sim-rig`` as a subprocess; python-can's socketcand interface over 127.0.0.1 + the pty).

``--monitor off`` (default) switches SAMPLE_MONITOR off after ``connect()`` (which turns it on): one
frame per sample, the figure comparable with the README table (measured before the monitor existed).
``--monitor on`` keeps it: 2 frames per sample (SAMPLE_MONITOR + SAMPLE, joined on the counter).

Phase 1 (acquisition, ``--duration`` s): sine running, every frame decoded and checked by the
interlocks and handed to a sample listener. Reported:
- samples received (``frames_received``: SAMPLE frames), dropped (sample-counter gaps), duplicated;
  SAMPLE_MONITOR frames received and monitor gaps;
- reader-thread CPU s per 1000 CAN frames and per 1000 samples (equal with the monitor off;
  ``time.pthread_getcpuclockid`` of the reader thread: python-can's receive + decode + interlock checks +
  dispatch), and the decode + checks cost alone, measured by replaying the frames captured in this run
  (SAMPLE, and SAMPLE_MONITOR when on) through the same code path (``thread_time``), per CAN frame and
  per sample; ``*_core_fraction_at_rate`` = the cost per sample x rate (1.0 = one full core).
Phase 2 (interlock latency, ``--trips`` times): a host-only stroke limit below the sine amplitude is set
on the running stream; the first sample beyond it trips an ESTOP. Latency = ``time.monotonic()`` right
after the bus accepted the ESTOP frame minus the sample's ``host_time_s`` (monotonic stamp taken when
python-can handed the frame to the reader). Also reported: wire-to-reader delay of frames
(reception ``time.time()`` minus the frame's timestamp set by the sender), which the latency above excludes.

Ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import can
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pzdrig.rig.config import CanConfig, RigConfig, RigLimits  # noqa: E402
from pzdrig.rig.rig import Rig  # noqa: E402
from pzdrig.rig.sim.launcher import SimRigProcess  # noqa: E402

AMPLITUDE_M, FREQUENCY_HZ, VOLTAGE_V = 0.010, 1.0, 50.0


class Capture:
    """Sample listener: counts and keeps the raw payload of every frame for the replay."""

    def __init__(self) -> None:
        self.count = 0
        self.active = True


SAMPLE_ID, MONITOR_ID = 0x180, 0x181


class PayloadRecorder(can.Listener):
    """SAMPLE (and SAMPLE_MONITOR) payloads in arrival order, up to ``limit`` samples; counts monitor frames."""

    def __init__(self, limit: int, monitor: bool) -> None:
        self.frames: list[tuple[int, bytes]] = []
        self.samples = 0
        self.monitor_frames = 0
        self.limit = limit
        self.monitor = monitor

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == MONITOR_ID:
            self.monitor_frames += 1
            if self.monitor and self.samples < self.limit:
                self.frames.append((MONITOR_ID, bytes(msg.data)))
        elif msg.arbitration_id == SAMPLE_ID and self.samples < self.limit:
            if self.monitor and not self.frames:
                return  # start at a monitor frame: the replay joins every sample to its own
            self.frames.append((SAMPLE_ID, bytes(msg.data)))
            self.samples += 1


class WireDelay(can.Listener):
    def __init__(self) -> None:
        self.delays_s: list[float] = []

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == 0x180:
            self.delays_s.append(time.time() - msg.timestamp)


def wait_until(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise RuntimeError(f"{what} not reached within {timeout_s} s")
        time.sleep(0.005)


def start_running(rig: Rig) -> None:
    rig.enable_hydraulics()
    wait_until(lambda: rig.status().state == "ENABLED_HOLD", 3.0, "ENABLED_HOLD")
    rig.set_voltage(VOLTAGE_V)
    rig.start_sine(AMPLITUDE_M, FREQUENCY_HZ)
    try:
        wait_until(lambda: rig.status().state == "RUNNING", 3.0, "RUNNING")
    except RuntimeError as exc:
        raise RuntimeError(f"{exc}: state {rig.status().state}, faults {[f'{f.code}: {f.reason}' for f in rig.faults]}") from None


def replay_cost_s(rig: Rig, frames: list[tuple[int, bytes]]) -> float:
    """CPU s of decode + interlock checks + Sample creation (+ the monitor join), on this run's real
    payloads, in total."""
    messages = [can.Message(arbitration_id=i, data=p, is_extended_id=False) for i, p in frames]
    handlers = {SAMPLE_ID: rig.actuator._handle_sample,  # the exact per-frame paths of the reader thread
                MONITOR_ID: rig.actuator._handle_monitor}
    rig.interlocks.set_limits(rig.limits.model_copy(update={"stroke_limit_m": 0.3, "force_limit_n": 32767.0,
                                                            "velocity_limit_m_s": 3.0}))
    listeners, rig._sample_listeners = rig._sample_listeners, []
    trip, rig.interlocks._trip = rig.interlocks._trip, lambda *a: None  # gaps in the capture must not act
    try:
        start = time.thread_time()
        for message in messages:
            handlers[message.arbitration_id](message, 0.0)
        return time.thread_time() - start
    finally:
        rig.interlocks._trip = trip
        rig._sample_listeners = listeners
        rig.interlocks.set_limits(rig.limits)


def run_mode(mode: str, config: RigConfig, duration_s: float, trips: int, rate_hz: float, monitor: bool) -> dict:
    rig = Rig.from_config(config)
    rig.connect()  # switches the monitor on
    try:
        if not monitor:
            rig.configure_sampling(rate_hz, monitor=False)
        capture = Capture()

        def count(sample) -> None:
            capture.count += 1

        rig.add_sample_listener(count)
        recorder = PayloadRecorder(limit=int(rate_hz * 10), monitor=monitor)
        start_running(rig)
        time.sleep(0.3)
        rig.interlocks.frames_missing = rig.interlocks.frames_duplicated = 0
        faults_before = len(rig.interlocks.fault_history)
        monitor_gaps0 = rig.actuator.monitor_gaps
        rig.add_frame_listener(recorder)
        counted0, cpu0, proc0, wall0 = capture.count, rig.reader_cpu_time_s, time.process_time(), time.monotonic()
        counter0 = rig.last_sample.counter if rig.last_sample else 0
        time.sleep(duration_s)
        counted1, cpu1, proc1, wall1 = capture.count, rig.reader_cpu_time_s, time.process_time(), time.monotonic()
        counter1 = rig.last_sample.counter if rig.last_sample else 0
        monitor_gaps1 = rig.actuator.monitor_gaps
        rig.remove_frame_listener(recorder)
        received = counted1 - counted0
        frames_per_sample = 2 if monitor else 1
        missing, duplicated = rig.interlocks.frames_missing, rig.interlocks.frames_duplicated
        acquisition_faults = [f"{f.code}: {f.reason}" for f in rig.interlocks.fault_history[faults_before:]]
        reader_per_sample = (cpu1 - cpu0) / max(received, 1)
        replayed_samples = recorder.samples
        replayed_frames = len(recorder.frames)
        replay_s = replay_cost_s(rig, recorder.frames)
        per_sample = replay_s / max(replayed_samples, 1)
        result = {
            "mode": mode,
            "monitor": "on" if monitor else "off",
            "can_frames_per_sample": frames_per_sample,
            "sample_rate_hz": rate_hz,
            "duration_s": round(wall1 - wall0, 3),
            "frames_received": received,
            "frames_expected_at_rate": round(rate_hz * (wall1 - wall0)),
            "frames_dropped": missing,
            "frames_duplicated": duplicated,
            "counter_span_mod_65536": (counter1 - counter0) % 65536,
            "monitor_frames_received": recorder.monitor_frames,
            "monitor_gaps": monitor_gaps1 - monitor_gaps0,
            "reader_cpu_s_per_1000_frames": round(reader_per_sample / frames_per_sample * 1000, 5),
            "reader_cpu_s_per_1000_samples": round(reader_per_sample * 1000, 5),
            "reader_core_fraction_at_rate": round(reader_per_sample * rate_hz, 4),
            "decode_checks_cpu_s_per_1000_frames": round(replay_s / max(replayed_frames, 1) * 1000, 5),
            "decode_checks_cpu_s_per_1000_samples": round(per_sample * 1000, 5),
            "decode_checks_core_fraction_at_rate": round(per_sample * rate_hz, 4),
            "replayed_frames": replayed_frames,
            "replayed_samples": replayed_samples,
            "process_cpu_fraction": round((proc1 - proc0) / (wall1 - wall0), 3),
            "heartbeat_max_interval_s": round(rig.heartbeat_max_interval_s, 4),
            "acquisition_faults": acquisition_faults,
        }
        result.update(measure_latency(rig, trips))
        return result
    finally:
        rig.close()


def measure_latency(rig: Rig, trips: int) -> dict:
    wire = WireDelay()
    latencies: list[float] = []
    other_faults: list[str] = []
    tight = rig.limits.model_copy(update={"stroke_limit_m": AMPLITUDE_M / 2})
    failed: list[str] = []
    while len(latencies) < trips and len(failed) < max(3, trips // 4):
        rig.remove_frame_listener(wire)
        rig.interlocks.set_limits(rig.limits)
        try:
            rig.reset_faults()
            start_running(rig)
            time.sleep(0.05)
            wait_until(lambda: rig.last_sample is not None and abs(rig.last_sample.displacement_m) < AMPLITUDE_M / 3,
                       3.0, "sine inside the tight limit")
            n_before = len(rig.trip_latencies_s)
            rig.add_frame_listener(wire)
            rig.interlocks.set_limits(tight)  # host only: the rig firmware keeps its own, wider limits
            wait_until(lambda n=n_before: len(rig.trip_latencies_s) > n, 3.0, "stroke trip")
        except Exception as exc:  # noqa: BLE001 - recorded in the result, the next attempt goes on
            failed.append(f"{type(exc).__name__}: {exc}")
            continue
        rig.remove_frame_listener(wire)
        latencies.append(rig.trip_latencies_s[n_before])
        codes = [f.code for f in rig.faults]
        if codes[:1] != ["STROKE_LIMIT"]:
            other_faults.append(",".join(codes))
    rig.remove_frame_listener(wire)
    rig.interlocks.set_limits(rig.limits)
    lat = np.array(latencies) * 1e3
    delays = np.array(wire.delays_s) * 1e3
    return {
        "trips": len(latencies),
        "interlock_latency_median_ms": round(float(np.median(lat)), 4) if len(lat) else None,
        "interlock_latency_p99_ms": round(float(np.percentile(lat, 99)), 4) if len(lat) else None,
        "interlock_latency_max_ms": round(float(lat.max()), 4) if len(lat) else None,
        "wire_to_reader_delay_median_ms": round(float(np.median(delays)), 4) if len(delays) else None,
        "wire_to_reader_delay_p99_ms": round(float(np.percentile(delays, 99)), 4) if len(delays) else None,
        "latency_trips_with_other_first_fault": other_faults,
        "latency_attempts_failed": failed,
    }


def virtual_mode(args) -> dict:
    from pzdrig.rig.sim.simulated_rig import SimulatedRig

    sim = SimulatedRig(seed=1).start()
    try:
        return run_mode("virtual", sim.rig_config(sample_rate_hz=args.rate, limits=RigLimits()),
                        args.duration, args.trips, args.rate, args.monitor == "on")
    finally:
        sim.stop()


def socketcand_mode(args) -> dict:
    sim = SimRigProcess(seed=1)
    try:
        info = sim.endpoints
        cand = info["socketcand"]
        config = RigConfig(can=CanConfig(interface="socketcand", channel=cand["channel"],
                                         extra={"host": cand["host"], "port": cand["port"], "tcp_tune": True}),
                           amplifier_url=info["amplifier_pty"], sample_rate_hz=args.rate, limits=RigLimits())
        return run_mode("socketcand", config, args.duration, args.trips, args.rate, args.monitor == "on")
    finally:
        sim.stop()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="acquisition time per mode, s (default 60)")
    parser.add_argument("--rate", type=float, default=5000.0, help="sample rate, Hz (default 5000)")
    parser.add_argument("--trips", type=int, default=40, help="interlock trips for the latency figure (default 40)")
    parser.add_argument("--modes", default="virtual,socketcand", help="comma-separated: virtual,socketcand")
    parser.add_argument("--monitor", choices=("on", "off"), default="off",
                        help="SAMPLE_MONITOR frames: off (default; 1 frame per sample, comparable with the README "
                             "table) or on (2 frames per sample, as connect() sets it)")
    args = parser.parse_args()
    results = []
    for mode in args.modes.split(","):
        result = {"virtual": virtual_mode, "socketcand": socketcand_mode}[mode](args)
        results.append(result)
        print(f"[{mode}] monitor {result['monitor']}: {result['frames_received']} samples in {result['duration_s']} s "
              f"(expected ~{result['frames_expected_at_rate']}), dropped {result['frames_dropped']}, "
              f"duplicated {result['frames_duplicated']}; {result['monitor_frames_received']} SAMPLE_MONITOR "
              f"frames, {result['monitor_gaps']} monitor gaps")
        print(f"[{mode}] reader thread {result['reader_cpu_s_per_1000_frames']} CPU s / 1000 frames, "
              f"{result['reader_cpu_s_per_1000_samples']} / 1000 samples "
              f"({result['reader_core_fraction_at_rate'] * 100:.1f} % of a core at {args.rate:g} Hz); decode+checks "
              f"{result['decode_checks_cpu_s_per_1000_frames']} CPU s / 1000 frames, "
              f"{result['decode_checks_cpu_s_per_1000_samples']} / 1000 samples "
              f"({result['decode_checks_core_fraction_at_rate'] * 100:.2f} % of a core)")
        print(f"[{mode}] interlock latency (sample arrival -> ESTOP sent) median "
              f"{result['interlock_latency_median_ms']} ms, p99 {result['interlock_latency_p99_ms']} ms over "
              f"{result['trips']} trips; wire->reader delay median {result['wire_to_reader_delay_median_ms']} ms, "
              f"p99 {result['wire_to_reader_delay_p99_ms']} ms")
        print(f"[{mode}] process CPU {result['process_cpu_fraction'] * 100:.0f} % of a core; heartbeat max interval "
              f"{result['heartbeat_max_interval_s']} s; faults during acquisition: {result['acquisition_faults'] or 'none'}")
    summary = {
        "benchmark": "acquisition",
        "machine_cpus": os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "monitor": args.monitor,
        "can_frames_per_sample": 2 if args.monitor == "on" else 1,
        "results": results,
        "goals_met": {
            r["mode"]: {
                "zero_dropped": r["frames_dropped"] == 0,
                "p99_latency_le_2ms": r["interlock_latency_p99_ms"] is not None and r["interlock_latency_p99_ms"] <= 2.0,
                "decode_checks_le_25pct_core": r["decode_checks_core_fraction_at_rate"] <= 0.25,
                "reader_thread_le_25pct_core": r["reader_core_fraction_at_rate"] <= 0.25,
            } for r in results
        },
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
