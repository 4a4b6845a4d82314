"""Rig configuration (pydantic): CAN bus, amplifier port, host-side limits, sampling.

Limits are named parameters with bounds (lmfit style): every field says its unit in the name and
its allowed range, so a bad value is refused with an error that names the field and the limit.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

VOLTAGE_MIN_V = -20.0
"""Lowest voltage the piezo stack (PPA80L class) accepts, V."""
VOLTAGE_MAX_V = 150.0
"""Highest voltage the piezo stack accepts, V."""


class CanConfig(BaseModel):
    """python-can bus settings.

    Every field left empty is resolved by python-can itself (``CAN_INTERFACE``, ``CAN_CHANNEL``,
    ``CAN_BITRATE`` environment variables, ``~/.canrc`` / ``/etc/can.conf``), so an empty
    ``CanConfig()`` means "use python-can's own configuration".
    """

    model_config = ConfigDict(extra="forbid")

    interface: str | None = Field(None, description="python-can interface: virtual, socketcan, pcan, kvaser, socketcand, ...")
    channel: str | int | None = Field(None, description="interface channel, e.g. can0, PCAN_USBBUS1, 0")
    bitrate: int | None = Field(None, gt=0, le=1_000_000, description="bit rate, bit/s (classic CAN ≤ 1 Mbit/s)")
    extra: dict[str, Any] = Field(default_factory=dict, description="further can.Bus kwargs, e.g. host/port for socketcand")

    def bus_kwargs(self) -> dict[str, Any]:
        """The keyword arguments for ``can.Bus(**kwargs)``; empty fields are left to python-can."""
        kwargs: dict[str, Any] = {}
        for name in ("interface", "channel", "bitrate"):
            value = getattr(self, name)
            if value is not None:
                kwargs[name] = value
        kwargs.update(self.extra)
        return kwargs


class RigLimits(BaseModel):
    """Host-side interlock limits (SI). The same stroke/force/velocity/temperature limits are also
    sent to the rig controller (LIMIT_CONFIG), so both sides enforce them."""

    model_config = ConfigDict(extra="forbid")

    stroke_limit_m: float = Field(0.05, gt=0.0, le=0.32767, description="|displacement| limit, m")
    force_limit_n: float = Field(20_000.0, gt=0.0, le=32_767.0, description="|force| limit, N")
    velocity_limit_m_s: float = Field(1.0, gt=0.0, le=3.2767, description="|velocity| limit, m/s")
    acceleration_limit_m_s2: float = Field(
        50.0, gt=0.0, le=10_000.0,
        description="|acceleration| limit of a streamed reference (checked before a run by its planner), m/s²")
    servo_bandwidth_hz: float = Field(
        25.0, gt=0.0, le=1_000.0,
        description="highest reference frequency the actuator's servo follows (the sim's: 25 Hz), Hz")
    damper_temperature_limit_c: float = Field(80.0, gt=0.0, le=200.0, description="damper oil temperature limit, °C")
    voltage_min_v: float = Field(VOLTAGE_MIN_V, ge=VOLTAGE_MIN_V, le=VOLTAGE_MAX_V, description="lowest stack voltage, V")
    voltage_max_v: float = Field(VOLTAGE_MAX_V, ge=VOLTAGE_MIN_V, le=VOLTAGE_MAX_V, description="highest stack voltage, V")
    supply_pressure_min_pa: float = Field(
        0.0, ge=0.0, le=655.35e5, description="lowest supply pressure while running, Pa (0 = host check off)"
    )
    displacement_jump_limit_m: float = Field(0.005, gt=0.0, le=0.65535, description="|change| between consecutive samples, m")
    velocity_jump_limit_m_s: float = Field(0.5, gt=0.0, le=6.5535, description="|change| between consecutive samples, m/s")
    force_jump_limit_n: float = Field(5_000.0, gt=0.0, le=65_535.0, description="|change| between consecutive samples, N")
    frozen_sensor_samples: int = Field(
        200, ge=0, le=1_000_000, description="identical consecutive values of one channel that trip SENSOR_FROZEN (0 = off)"
    )
    stale_sample_periods: int = Field(50, ge=2, le=100_000, description="SAMPLE silence that trips STALE_FEEDBACK, sample periods")
    stale_sample_min_s: float = Field(0.2, gt=0.0, le=10.0, description="floor of the SAMPLE silence limit, s")
    status_timeout_s: float = Field(0.2, gt=0.0, le=10.0, description="RIG_STATUS silence that trips STALE_FEEDBACK, s")

    @model_validator(mode="after")
    def _voltage_order(self) -> RigLimits:
        if self.voltage_min_v >= self.voltage_max_v:
            raise ValueError(
                f"voltage_min_v ({self.voltage_min_v} V) must be below voltage_max_v ({self.voltage_max_v} V)"
            )
        return self


class RigConfig(BaseModel):
    """Everything needed to connect to one rig (real or simulated)."""

    model_config = ConfigDict(extra="forbid")

    can: CanConfig = Field(default_factory=CanConfig)
    amplifier_url: str = Field(..., min_length=1, description="pyserial URL: /dev/ttyUSB0, /dev/pts/N, loop://, ...")
    amplifier_baudrate: int = Field(115_200, ge=9_600, le=115_200, description="serial baud rate, bit/s")
    amplifier_timeout_s: float = Field(0.5, gt=0.0, le=10.0, description="reply timeout per amplifier command, s")
    amplifier_poll_period_s: float = Field(0.2, gt=0.0, le=10.0, description="amplifier status poll period, s")
    limits: RigLimits = Field(default_factory=RigLimits)
    sample_rate_hz: float = Field(1000.0, ge=1.0, le=5000.0, description="SAMPLE frame rate, Hz")
    heartbeat_period_s: float = Field(0.02, gt=0.0, le=0.05, description="HEARTBEAT period, s (rig trips after 0.1 s)")
    heartbeat_process: bool | None = Field(
        None, description="send HEARTBEAT from a child process that shares no GIL with the host; "
                          "None = auto: on for socketcan, socketcand and kvaser (a second handle on the channel)")
    heartbeat_host_timeout_s: float = Field(
        0.25, ge=0.05, le=2.0, description="the heartbeat process stops beating when the host has not fed it "
                                           "for this long, s (the rig trips 0.1 s later)")
    heartbeat_rt_priority: int = Field(
        10, ge=0, le=99, description="SCHED_FIFO priority of the heartbeat process (0 = normal scheduling; "
                                     "needs CAP_SYS_NICE or ulimit -r, else it runs normally and says so)")
