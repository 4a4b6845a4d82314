"""Standalone simulated rig process: socketcand (channel can0) + amplifier pty + control channel.

Prints one JSON line with the endpoints on stdout, then runs until SIGINT/SIGTERM; on exit the
actuator is held and the amplifier discharged.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading

from pzdrig.rig.sim.amplifier_device import LineEndpoint
from pzdrig.rig.sim.control import ControlServer
from pzdrig.rig.sim.pty_endpoint import PtyEndpoint
from pzdrig.rig.sim.simulated_rig import SimulatedRig
from pzdrig.rig.sim.socketcand_server import SocketcandServer


def run(
    host: str = "127.0.0.1",
    port: int = 29536,
    control_port: int = 0,
    channel: str = "can0",
    seed: int | None = None,
) -> int:
    sim = SimulatedRig(seed=seed).start()
    assert sim.amplifier is not None
    cand = SocketcandServer(sim.channel, host, port, channel).start()
    pty = PtyEndpoint(LineEndpoint(sim.amplifier))
    pty.start()
    control = ControlServer(sim, "127.0.0.1", control_port).start()
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    print(
        json.dumps(
            {
                "socketcand": {"host": cand.host, "port": cand.port, "channel": channel},
                "amplifier_pty": pty.path,
                "control": {"host": control.host, "port": control.port, "protocol": "json-lines"},
                "pid": os.getpid(),
            }
        ),
        flush=True,
    )
    try:
        while not done.wait(0.5):
            if sim.firmware is not None and sim.firmware.error is not None:
                print(f"sim-rig: firmware died: {sim.firmware.error!r}", file=sys.stderr, flush=True)
                return 1
    finally:
        control.stop()
        cand.stop()
        sim.stop()
        pty.stop()
    return 0
