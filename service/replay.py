"""Replay a recorded CAN log (BLF/ASC, python-can LogReader) into a new capture.

The log's SAMPLE frames after the run's SAMPLE_CONFIG go through the same ``Capture`` as live data; each sine ``WAVEFORM_CMD``
in the log opens the next step's window (warm-up discarded, cycles recorded, from the source
run's sequence). A sine command that arrives before the window is full restarts the same step
(an attempt the operator held). Voltage comes from the source run's step documents (the amplifier
is not on the CAN bus); temperature from the logged RIG_STATUS frames. A streamed step starts at its
STREAM command (window: ``warmup_s`` discarded, then its reference's duration + 0.5 s). The monitor's
columns and ``voltage_command_v`` are not replayed (NaN): SAMPLE_MONITOR is not decoded here and the
voltage commands travel on the amplifier's serial line.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import can
from pzdrig.rig.protocol.dbc import load_database
from pzdrig.rig.records import Sample
from pzdrig.service.engine.capture import Capture
from pzdrig.service.engine.documents import SAMPLE_DATA_KEYS, DocumentRouter
from pzdrig.service.engine.states import RunState, RunStateMachine
from pzdrig.service.sequences import Sequence
from pzdrig.service.storage.db import Database
from pzdrig.service.storage.run_store import RunJsonWriter, read_run_json, run_dir
from pzdrig.service.storage.segments import SegmentWriter

SINE_MODE = 1
STREAM_MODE = 4  # WAVEFORM_CMD.waveform_mode STREAM: a streamed step's start
STREAM_TAIL_S = 0.5  # as the engine's StreamedStep window


def find_can_log(directory: Path) -> Path:
    for name in ("can.blf", "can.asc"):
        if (directory / name).is_file():
            return directory / name
    raise FileNotFoundError(f"{directory}: no can.blf or can.asc to replay")


def replay_run(db: Database, runs_dir: Path, source_run_id: str, new_run_id: str, operator: str | None,
               flush_period_s: float = 0.5) -> dict[str, Any]:
    """Decode the source run's CAN log into run ``new_run_id``; return its summary."""
    source_dir = run_dir(runs_dir, source_run_id)
    log_path = find_can_log(source_dir)
    source = read_run_json(source_dir)
    sequence = Sequence.model_validate(source["start"]["sequence"])
    measured = {s["index"]: s.get("voltage_measured_v", s.get("voltage_v")) for s in source.get("steps", [])}
    database = load_database()
    sample_id = database.get_message_by_name("SAMPLE").frame_id
    status_id = database.get_message_by_name("RIG_STATUS").frame_id
    waveform_id = database.get_message_by_name("WAVEFORM_CMD").frame_id
    config_id = database.get_message_by_name("SAMPLE_CONFIG").frame_id
    waiting_for_config = False
    with can.LogReader(str(log_path)) as reader:
        for msg in reader:
            if msg.arbitration_id == config_id:
                waiting_for_config = True
                break

    db.insert_run(new_run_id, sequence.model_dump(mode="json"), operator, len(sequence.steps),
                  source_run_id=source_run_id)
    machine = RunStateMachine()
    directory = run_dir(runs_dir, new_run_id)
    writer = SegmentWriter(directory / "samples", flush_period_s)
    router = DocumentRouter([RunJsonWriter(directory)])
    capture = Capture(writer, sequence.sample_rate_hz)
    for state in (RunState.ARMING, RunState.RUNNING):
        machine.to(state)
        db.update_run(new_run_id, state=state.value, started_at=time.time())
    start = dict(source["start"])
    start.pop("uid", None)
    start.update({"run_id": new_run_id, "replay_of": source_run_id, "can_log": log_path.name, "operator": operator})
    router.emit("start", start)
    router.emit("descriptor", {"name": "primary", "data_keys": SAMPLE_DATA_KEYS,
                               "configuration": {"sample_rate_hz": sequence.sample_rate_hz}})
    next_step = 0
    window = None
    frames = 0

    def close_window() -> None:
        nonlocal window
        if window is None:
            return
        step = sequence.steps[window.index]
        excitation = step.excitation
        router.emit("step", {"index": window.index, "voltage_v": step.voltage_v,
                             "voltage_measured_v": measured.get(window.index),
                             "frequency_hz": getattr(excitation, "frequency_hz", 0.0),
                             "amplitude_mm": getattr(excitation, "amplitude_mm", None),
                             "offset_mm": getattr(excitation, "offset_mm", 0.0),
                             "motion": excitation.model_dump(mode="json"),
                             "warmup_cycles": step.warmup_cycles, "cycles": step.cycles,
                             "samples": window.recorded, "discarded_samples": window.discarded,
                             "first_time_s": window.first_time_s, "last_time_s": window.last_time_s})
        window = None

    try:
        with can.LogReader(str(log_path)) as reader:
            for msg in reader:
                frames += 1
                if msg.arbitration_id == config_id:
                    waiting_for_config = False  # samples count from the run's SAMPLE_CONFIG on, as live
                elif msg.arbitration_id == sample_id:
                    if waiting_for_config:
                        continue
                    values = database.decode_message(sample_id, msg.data, decode_choices=False)
                    capture.on_sample(Sample(int(values["sample_counter"]), msg.timestamp,
                                             values["displacement_mm"] * 1e-3, values["velocity_mm_s"] * 1e-3,
                                             float(values["force_n"])))
                elif msg.arbitration_id == status_id:
                    values = database.decode_message(status_id, msg.data, decode_choices=False)
                    capture.damper_temperature_c = float(values["damper_temperature_c"])
                elif msg.arbitration_id == waveform_id:
                    values = database.decode_message(waveform_id, msg.data, decode_choices=False)
                    if int(values["waveform_mode"]) not in (SINE_MODE, STREAM_MODE):
                        continue
                    if window is not None and not window.done.is_set():
                        index = window.index  # the attempt was held: restart the same step
                        capture.end_step()
                        window = None
                    else:
                        close_window()
                        index = next_step
                    if index >= len(sequence.steps):
                        continue
                    step = sequence.steps[index]
                    rate = sequence.sample_rate_hz
                    capture.voltage_v = float(measured.get(index) or step.voltage_v)
                    tail_s = STREAM_TAIL_S if step.streamed else 0.0
                    window = capture.begin_step(index, round(step.warmup_duration_s * rate),
                                                round((step.duration_s - step.warmup_duration_s + tail_s) * rate),
                                                not_before_s=msg.timestamp)
                    next_step = index + 1
        close_window()
        capture.end_step()
        final, reason = RunState.COMPLETED, f"replayed {frames} frames from {source_run_id}/{log_path.name}"
    except Exception as exc:  # noqa: BLE001 - any replay failure ends the replay as failed, with its reason
        final, reason = RunState.FAILED, f"replay of {log_path} failed: {type(exc).__name__}: {exc}"
    writer.close()
    router.emit("stop", {"exit_status": final.value, "reason": reason, "num_samples": writer.rows_written,
                         "counter_gaps": len(capture.gaps)})
    machine.to(final)
    db.update_run(new_run_id, state=final.value, reason=reason, samples=writer.rows_written, stopped_at=time.time(),
                  progress=1.0 if final is RunState.COMPLETED else 0.0)
    return {"id": new_run_id, "state": final.value, "reason": reason, "samples": writer.rows_written}
