"""TripReaction: what an interlock trip does, on the thread that detected it (never raises).

Order: the actuator command at once (ESTOP always; HOLD / ramp to neutral unless the rig reports
FAULT or DISABLED, where it refuses waveform commands and has stopped anyway), ``stop_motion`` (the
setpoint streamer told to stop, without waiting), host state FAULT in the heartbeat, the amplifier's 0 V handed to the ``AmplifierWorker`` (no serial I/O here), then the
fault listeners. Sample arrival -> stop command sent is recorded in ``latencies_s``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

from pzdrig.rig.amplifier_worker import AmplifierWorker
from pzdrig.rig.drivers.actuator import ESTOP_SOURCE_INTERLOCK, HydraulicActuator
from pzdrig.rig.drivers.heartbeat import HOST_FAULT, Heartbeat
from pzdrig.rig.interlocks import Reaction
from pzdrig.rig.protocol.enums import RigState
from pzdrig.rig.records import Fault


class TripReaction:
    """The ``Interlocks`` trip callback of a ``Rig``; see the module docstring."""

    def __init__(self, actuator: HydraulicActuator, heartbeat: Heartbeat,
                 amplifier_worker: AmplifierWorker) -> None:
        self.actuator = actuator
        self.heartbeat = heartbeat
        self.amplifier_worker = amplifier_worker
        self.stop_motion: Callable[[], None] | None = None
        """Called after the actuator command (must not block or raise): e.g. stop the setpoint streamer."""
        self.fault_listeners: list[Callable[[Fault], None]] = []
        """Called with the Fault after the safe reaction was started (replace the list, do not mutate it)."""
        self.latencies_s: list[float] = []
        """Sample arrival -> stop command sent, s, for every sample-triggered trip."""

    def rig_already_stopped(self) -> bool:
        """The rig controller reports FAULT (it stopped by itself) or DISABLED (servo valve closed):
        it refuses waveform commands there, so none is sent (ESTOP is always sent)."""
        status = self.actuator.latest_status
        return status is not None and status.state in (RigState.FAULT.name, RigState.DISABLED.name)

    def __call__(self, fault: Fault, reaction: Reaction, sample_time_s: float | None) -> None:
        sent: float | None = None
        try:
            if reaction is Reaction.ESTOP:
                sent = self.actuator.estop(ESTOP_SOURCE_INTERLOCK)
            elif self.rig_already_stopped():
                pass
            elif reaction is Reaction.RAMP_TO_NEUTRAL:
                sent = self.actuator.ramp_to_neutral()
            elif reaction is Reaction.HOLD:
                sent = self.actuator.hold()
        except Exception:  # noqa: BLE001 - the link records BUS_ERROR itself
            pass
        if self.stop_motion is not None:
            with contextlib.suppress(Exception):
                self.stop_motion()
        self.heartbeat.host_state = HOST_FAULT
        if sent is not None and sample_time_s is not None:
            self.latencies_s.append(sent - sample_time_s)
        self.amplifier_worker.zero_soon()  # the worker does the serial I/O, never the reader
        for cb in self.fault_listeners:
            with contextlib.suppress(Exception):  # a listener must not stop the next one
                cb(fault)
