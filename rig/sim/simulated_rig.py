"""In-process simulated rig: firmware on a python-can ``virtual`` channel + amplifier on ``pzdsim://``.

    sim = SimulatedRig()
    sim.start()
    config = sim.rig_config()          # RigConfig pointing pzdrig at the sim
    sim.faults.set("drop_frames", rate=0.01)
    ...
    sim.stop()

Each instance gets a unique channel and amplifier name, so several can run side by side.
"""

from __future__ import annotations

import gc
import itertools
import os
import threading

import can
from pzdrig.rig.sim.amplifier_device import LineEndpoint, SimAmplifier, register_endpoint, unregister_endpoint
from pzdrig.rig.sim.faults import FaultInjector
from pzdrig.rig.sim.firmware import FirmwareParams, SimRigController
from pzdrig.rig.sim.plant import Plant, PlantParams
from pzdrig.rig.sim.sensors import SensorModel, SensorParams

_COUNTER = itertools.count(1)
_WARM = threading.Lock()
_warmed = False


def warm_up() -> None:
    """Compile the numba kernels once per process (a few seconds on first use, cached on disk)."""
    global _warmed
    with _WARM:
        if not _warmed:
            plant = Plant()
            with plant.lock:
                plant.set_sampling(1000.0)
            plant.advance_to(0.002)
            _warmed = True
        # Move everything loaded so far (numba, scipy, cantools ...) out of the collector's way: a full
        # collection over it stalls every thread, the firmware's included, for up to ~0.2 s.
        gc.freeze()


class SimulatedRig:
    """The whole simulated rig (plant, sensors, firmware, amplifier) in this process."""

    def __init__(
        self,
        params: PlantParams | None = None,
        sensor_params: SensorParams | None = None,
        firmware_params: FirmwareParams | None = None,
        name: str | None = None,
        seed: int | None = None,
    ) -> None:
        self.name = name or f"pzdsim-{os.getpid()}-{next(_COUNTER)}"
        self.channel = self.name
        self.params = params or PlantParams()
        self.sensor_params = sensor_params
        self.firmware_params = firmware_params
        self.seed = seed
        self.faults = FaultInjector()
        self.plant: Plant | None = None
        self.firmware: SimRigController | None = None
        self.amplifier: SimAmplifier | None = None
        self._bus: can.BusABC | None = None

    @property
    def amplifier_url(self) -> str:
        return f"pzdsim://{self.name}"

    def start(self) -> SimulatedRig:
        if self.firmware is not None:
            return self
        warm_up()
        self.plant = Plant(self.params)
        self.amplifier = SimAmplifier(self.plant, self.params.amplifier, seed=self.seed)
        register_endpoint(self.name, LineEndpoint(self.amplifier))
        self._bus = can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False)
        self.firmware = SimRigController(
            self._bus,
            self.plant,
            SensorModel(self.sensor_params, self.seed),
            self.faults,
            self.firmware_params,
            self.seed,
        )
        self.faults.add_observer(self._on_fault_change)
        self.firmware.start()
        return self

    def _on_fault_change(self, name: str, params: dict | None) -> None:
        if name == "amplifier_disconnect" and self.amplifier is not None:
            self.amplifier.set_disconnected(params is not None)
        if self.firmware is not None:
            self.firmware.on_fault_change(name, params)

    def stop(self) -> None:
        """Stop the firmware (actuator held where it is), discharge the amplifier, free the names."""
        if self.firmware is None:
            return
        self.firmware.stop()
        if self.amplifier is not None:
            self.amplifier.power_on_reset()
        unregister_endpoint(self.name)
        if self._bus is not None:
            self._bus.shutdown()
        self.firmware = None

    def __enter__(self) -> SimulatedRig:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def can_kwargs(self) -> dict:
        """``can.Bus(**kwargs)`` arguments for a host bus on this sim."""
        return {"interface": "virtual", "channel": self.channel}

    def rig_config(self, **overrides):
        """A ``rig.config.RigConfig`` pointing pzdrig at this sim (extra fields via overrides)."""
        from pzdrig.rig.config import CanConfig, RigConfig

        return RigConfig(
            can=CanConfig(interface="virtual", channel=self.channel),
            amplifier_url=self.amplifier_url,
            **overrides,
        )

    def truth(self) -> dict:
        """The noise-free physical state (for tests and benchmarks)."""
        assert self.plant is not None, "SimulatedRig is not started"
        with self.plant.lock:
            t = self.plant.truth()
        if self.firmware is not None:
            t.update(
                rig_state=self.firmware.state,
                fault_bits=self.firmware.fault_bits,
                realtime_factor=round(self.firmware.realtime_factor, 1),  # plant s per wall s integrating
            )
        return t
