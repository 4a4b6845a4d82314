"""Simulated rig: physics (damper, piezo stack, actuator, sensors, amplifier), firmware, transports.

Importing this package registers the ``pzdsim://`` pyserial URL scheme. Heavy parts are imported
lazily: ``from rig.sim import SimulatedRig`` or ``rig.sim.damper.equivalent_damping_true``.
"""

from __future__ import annotations

import serial

if "pzdrig.rig.sim" not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append("pzdrig.rig.sim")

__all__ = ["SimulatedRig", "FaultInjector", "equivalent_damping_true"]


def __getattr__(name: str):
    if name == "SimulatedRig":
        from pzdrig.rig.sim.simulated_rig import SimulatedRig

        return SimulatedRig
    if name == "FaultInjector":
        from pzdrig.rig.sim.faults import FaultInjector

        return FaultInjector
    if name == "equivalent_damping_true":
        from pzdrig.rig.sim.damper import equivalent_damping_true

        return equivalent_damping_true
    raise AttributeError(name)
