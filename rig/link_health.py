"""link_health: the ``Rig``'s JSON-able CAN link diagnostics (threads, heartbeat figure, frame counts)."""

from __future__ import annotations

from typing import Any

from pzdrig.rig.drivers.actuator import HydraulicActuator
from pzdrig.rig.drivers.heartbeat import Heartbeat
from pzdrig.rig.link.can_link import CanLink
from pzdrig.rig.setpoints import SetpointPlayer


def link_health(link: CanLink, heartbeat: Heartbeat, actuator: HydraulicActuator,
                setpoints: SetpointPlayer) -> dict[str, Any]:
    """reader/heartbeat liveness, heartbeat mode, pid, scheduling, period and longest interval (s), frames
    received, listener frames dropped, channel info, monitor on and monitor gaps (SAMPLEs without their
    SAMPLE_MONITOR), setpoint streamer alive."""
    streamer = setpoints.streamer
    return {"reader_alive": link.reader_alive, "heartbeat_alive": heartbeat.alive,
            "heartbeat_mode": heartbeat.mode, "heartbeat_pid": heartbeat.pid,
            "heartbeat_scheduling": heartbeat.scheduling,
            "heartbeat_period_s": heartbeat.period_s,
            "heartbeat_max_interval_s": heartbeat.max_interval_s,
            "frames_received": link.frames_received, "listener_frames_dropped": link.frames_dropped,
            "channel_info": link.channel_info, "monitor_enabled": actuator.monitor_enabled,
            "monitor_gaps": actuator.monitor_gaps,
            "setpoint_streamer_alive": streamer is not None and streamer.alive}
