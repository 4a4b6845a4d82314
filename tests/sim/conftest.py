"""Fixtures for the simulated-rig tests: an in-process sim and a plain python-can host bus on it."""

from __future__ import annotations

import can
import pytest
from pzdrig.rig.sim import SimulatedRig
from sim_helpers import HostBus


@pytest.fixture
def sim():
    rig = SimulatedRig(seed=7).start()
    yield rig
    rig.stop()


@pytest.fixture
def host(sim):
    bus = can.Bus(interface="virtual", channel=sim.channel, receive_own_messages=False)
    h = HostBus(bus)
    yield h
    h.stop_heartbeat()
    bus.shutdown()
