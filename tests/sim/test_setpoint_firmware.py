"""The simulated firmware's setpoint stream and monitor, on the wire (a plain python-can host, the DBC by
name): rules of rig/protocol/README.md, "Setpoint stream"."""

from __future__ import annotations

import numpy as np
import pytest
from sim_helpers import of


def stream(host, points_mm, first_counter: int = 0, end: bool = True) -> None:
    chunks = [points_mm[i:i + 3] for i in range(0, len(points_mm), 3)]
    for k, chunk in enumerate(chunks):
        padded = list(chunk) + [0.0] * (3 - len(chunk))
        host.send("SETPOINT_STREAM", setpoint_counter=(first_counter + k) % 256,
                  setpoint_end=int(end and k == len(chunks) - 1), setpoint_points=len(chunk),
                  point_0_mm=padded[0], point_1_mm=padded[1], point_2_mm=padded[2])


@pytest.fixture
def enabled(sim, host):
    host.start_heartbeat()
    host.send("HYDRAULICS_CMD", hydraulics_enable=1, hydraulics_key=0x5A)
    host.send("SAMPLE_CONFIG", sample_rate_hz=1000, stream_enable=1, monitor_enable=1)
    host.send("SETPOINT_CONFIG", point_period_us=1000, stream_timeout_ms=100, setpoint_reset=1)
    host.collect(0.1)
    return host


def fault_codes(frames) -> list[int]:
    return [f.message.data[0] for f in frames if f.name == "FAULT"]


def test_a_short_stream_plays_every_point_and_ends_done(sim, enabled):
    points = list(np.round(np.linspace(0.0, 2.0, 200), 2))  # 0 → 2 mm in 0.2 s (10 mm/s)
    stream(enabled, points)
    enabled.send("WAVEFORM_CMD", waveform_mode=4, amplitude_mm=0, frequency_hz=0, offset_mm=0, cycles=0)
    frames = enabled.collect(0.6)
    status = of(frames, "SETPOINT_STATUS")
    assert status[-1].signals["setpoint_state"] == "DONE"
    assert status[-1].signals["setpoint_points_played"] == 200
    assert status[-1].signals["setpoint_last_counter"] == 66  # 67 frames
    assert np.median(np.diff([f.time_s for f in status])) == pytest.approx(0.020, abs=0.004)
    assert of(frames, "RIG_STATUS")[-1].signals["rig_state"] == "ENABLED_HOLD"
    stream_frames = [f for f in frames if f.name in ("SAMPLE", "SAMPLE_MONITOR")]
    if stream_frames[0].name == "SAMPLE":
        stream_frames = stream_frames[1:]  # its monitor frame went to the fixture's collect
    # each SAMPLE right after its monitor frame, with the same counter
    pairs = list(zip(stream_frames[0::2], stream_frames[1::2], strict=False))
    assert len(pairs) > 500
    assert all((m.name, s.name) == ("SAMPLE_MONITOR", "SAMPLE") for m, s in pairs)
    assert all(m.signals["sample_counter"] == s.signals["sample_counter"] for m, s in pairs)
    monitor = of(frames, "SAMPLE_MONITOR")
    setpoints = [f.signals["displacement_setpoint_mm"] for f in monitor]
    assert max(setpoints) == pytest.approx(2.0) and setpoints[-1] == pytest.approx(2.0)
    assert fault_codes(frames) == []


@pytest.mark.parametrize(("case", "code"), [("gap", 11), ("silence", 10), ("dry", 10)])
def test_gap_and_timeouts_hold_in_fault(sim, enabled, case, code):
    points = [0.0] * 300
    if case == "gap":
        stream(enabled, points, end=False)
        enabled.send("WAVEFORM_CMD", waveform_mode=4, amplitude_mm=0, frequency_hz=0, offset_mm=0, cycles=0)
        stream(enabled, [0.0, 0.0, 0.0], first_counter=102, end=False)  # 100 expected
    else:
        # silence: 300 points buffered, none after for 100 ms; dry: frames keep coming but too slowly
        stream(enabled, points, end=False)
        enabled.send("WAVEFORM_CMD", waveform_mode=4, amplitude_mm=0, frequency_hz=0, offset_mm=0, cycles=0)
        if case == "dry":
            for k in range(5):
                enabled.collect(0.05)
                stream(enabled, [0.0], first_counter=100 + k, end=False)  # 1 point per 50 ms
    frames = enabled.collect(0.8)
    assert code in fault_codes(frames)
    fault = next(f for f in frames if f.name == "FAULT" and f.message.data[0] == code)
    assert fault.signals["fault_action"] == "HOLD"
    assert of(frames, "SETPOINT_STATUS")[-1].signals["setpoint_state"] == "FAULT"
    assert of(frames, "RIG_STATUS")[-1].signals["rig_state"] == "FAULT"
    assert sim.truth()["mode"] == 0  # plant HOLD


@pytest.mark.parametrize("case", ["one_point", "beyond_stroke", "too_fast", "after_end"])
def test_invalid_streams_are_command_invalid(sim, enabled, case):
    if case == "one_point":
        stream(enabled, [1.0])
    elif case == "beyond_stroke":
        stream(enabled, [0.0, 60.0])  # firmware stroke limit 50 mm
    elif case == "too_fast":
        stream(enabled, [0.0, 1.0])  # 1 mm in 1 ms = 1 m/s > 0.5 m/s
    else:
        stream(enabled, [0.0, 0.1, 0.2])
        stream(enabled, [0.3], first_counter=1)
    enabled.send("WAVEFORM_CMD", waveform_mode=4, amplitude_mm=0, frequency_hz=0, offset_mm=0, cycles=0)
    frames = enabled.collect(0.2)
    assert 9 in fault_codes(frames)  # COMMAND_INVALID
    assert sim.truth()["mode"] != 3  # not streaming
