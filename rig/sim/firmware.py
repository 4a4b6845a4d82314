"""The simulated rig controller's firmware (SimRigController), on any python-can bus.

Implements every message of rig/protocol/pzdrig.dbc and the firmware rules of rig/protocol/README.md:
heartbeat watchdog (>100 ms -> HEARTBEAT_LOST, ramp to neutral, FAULT), ESTOP (latched, ramp to
neutral), hydraulics key, waveform limits (COMMAND_INVALID), run-time limits, supply pressure,
RIG_STATUS at 20 Hz and SAMPLE frames paced by the wall clock (the plant's sample clock is the
monotonic clock, so the mean rate is exact; frames go out in small batches every tick).

Layers, each built on the one before: ``firmware_params`` (wire codes, limits, timing),
``firmware_stream`` (clock, bus I/O under injected faults, SAMPLE and SAMPLE_MONITOR stream),
``firmware_supervision`` (state, ``trip``, watchdog, limits, RIG_STATUS), ``firmware_setpoints``
(setpoint ring, STREAM playing and its checks, SETPOINT_STATUS), ``firmware_commands`` (host frame
handlers) and this module: the main loop on its own thread.
"""

from __future__ import annotations

import logging
import threading
import time

import can
from pzdrig.rig.sim.faults import FaultInjector
from pzdrig.rig.sim.firmware_commands import FirmwareCommands
from pzdrig.rig.sim.firmware_params import (
    CAN_ERR_BUSOFF,
    ENABLED_HOLD,
    RAMPING,
    RUNNING,
    FirmwareLimits,
    FirmwareParams,
)
from pzdrig.rig.sim.plant import Plant
from pzdrig.rig.sim.sensors import SensorModel

__all__ = ["FirmwareLimits", "FirmwareParams", "SimRigController"]

log = logging.getLogger(__name__)


class SimRigController(FirmwareCommands):
    """Firmware main loop on its own thread. ``bus`` is any python-can bus the host can reach."""

    def __init__(
        self,
        bus: can.BusABC,
        plant: Plant,
        sensors: SensorModel,
        faults: FaultInjector,
        params: FirmwareParams | None = None,
        seed: int | None = None,
    ) -> None:
        super().__init__(bus, plant, sensors, faults, params, seed)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self._rt_measure = [0.0, 0.0]  # (wall s in plant, plant s)

    # -- lifecycle -------------------------------------------------------------------------------
    def start(self) -> None:
        self._t0 = time.monotonic() - self.plant.time_s
        self._thread = threading.Thread(target=self._main, name="sim-rig-firmware", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    @property
    def realtime_factor(self) -> float:
        """Plant seconds simulated per wall second spent integrating (> 1 keeps up)."""
        wall, sim = self._rt_measure
        return sim / wall if wall > 0 else 0.0

    # -- main loop -------------------------------------------------------------------------------
    def _main(self) -> None:
        try:
            while not self._stop.is_set():
                self._cycle()
                deadline = self.now() + self.params.tick_s
                while not self._stop.is_set():
                    remaining = deadline - self.now()
                    if remaining <= 0:
                        break
                    msg = self._receive(remaining)
                    if msg is not None:
                        self._handle(msg)
        except (
            Exception
        ) as exc:  # never die silently: record it, go quiet (host: stale feedback), ramp to neutral
            self.error = exc
            log.exception("sim rig firmware died; ramping to neutral, bus silent")
            with self.plant.lock:
                self.plant.ramp_to(0.0, self.plant.params.actuator.neutral_ramp_velocity_m_s)
            while not self._stop.wait(0.005):  # the hydraulics keep obeying the last (safe) command
                with self.plant.lock:
                    self.plant.advance_to(self.now())

    def _cycle(self) -> None:
        now = self.now()
        while (msg := self._receive(0.0)) is not None:
            self._handle(msg)
        t_wall = time.perf_counter()
        with self.plant.lock:
            sim_before = self.plant.time_s
            raw = self.plant.advance_to(now)
            self._rt_measure[0] += time.perf_counter() - t_wall
            self._rt_measure[1] += self.plant.time_s - sim_before
            truth = self.plant.truth()
        if self.state == RUNNING and truth["mode"] == 0:
            self.state = ENABLED_HOLD  # finite sine finished
        if self.state == RAMPING and abs(truth["reference_m"]) < 1e-12:
            self.state = ENABLED_HOLD
        if len(raw):
            self._emit_samples(raw)
        self._check_runtime(truth, now)
        self._check_setpoints(now)
        self._check_watchdog(now)
        self._inject_error_frames(now)
        if now >= self._next_status:
            self._next_status = max(self._next_status + self.params.status_period_s, now)
            self._send_status(truth)
        self._maybe_send_setpoint_status(now)

    def on_fault_change(self, name: str, params: dict | None) -> None:
        """FaultInjector observer: immediate effects of switching a fault."""
        with self.plant.lock:
            if name == "supply_pressure_loss":
                nominal = self.plant.params.actuator.supply_pressure_nominal_pa
                self.plant.set_supply_target(float(params["pressure_pa"]) if params else nominal)
        if name == "bus_off" and params is not None:
            self._send_error_frame(CAN_ERR_BUSOFF)  # the last thing the bus hears from the controller
