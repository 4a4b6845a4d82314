"""JSON-lines control channel of the standalone sim (127.0.0.1 TCP): switch faults at run time.

One JSON object per line, one reply line each:

    {"cmd": "set", "fault": "drop_frames", "params": {"rate": 0.01}}  -> {"ok": true, "params": {...}}
    {"cmd": "clear", "fault": "drop_frames"}   ("fault" omitted: clear all) -> {"ok": true}
    {"cmd": "active"}                          -> {"ok": true, "faults": {...}}
    {"cmd": "truth"}                           -> {"ok": true, "truth": {...}}  (noise-free state)
    errors                                     -> {"ok": false, "error": "..."}
"""

from __future__ import annotations

import json
import socketserver
import threading
from typing import Any

from pzdrig.rig.sim.simulated_rig import SimulatedRig


def handle_request(sim: SimulatedRig, request: dict[str, Any]) -> dict[str, Any]:
    cmd = request.get("cmd")
    if cmd == "set":
        return {
            "ok": True,
            "params": sim.faults.set(str(request.get("fault")), **dict(request.get("params") or {})),
        }
    if cmd == "clear":
        sim.faults.clear(request.get("fault"))
        return {"ok": True}
    if cmd == "active":
        return {"ok": True, "faults": sim.faults.active()}
    if cmd == "truth":
        return {"ok": True, "truth": sim.truth()}
    raise ValueError(f"unknown cmd {cmd!r}; known: set, clear, active, truth")


class ControlServer:
    def __init__(self, sim: SimulatedRig, host: str = "127.0.0.1", port: int = 0) -> None:
        sim_ref = sim

        class Handler(socketserver.StreamRequestHandler):
            def handle(self) -> None:
                for raw in self.rfile:
                    try:
                        reply = handle_request(sim_ref, json.loads(raw))
                    except (ValueError, TypeError) as exc:
                        reply = {"ok": False, "error": str(exc)}
                    self.wfile.write((json.dumps(reply) + "\n").encode())
                    self.wfile.flush()

        socketserver.ThreadingTCPServer.allow_reuse_address = True
        self._server = socketserver.ThreadingTCPServer((host, port), Handler)
        self._server.daemon_threads = True
        self.host, self.port = self._server.server_address[:2]
        self._thread = threading.Thread(target=self._server.serve_forever, name="sim-control", daemon=True)

    def start(self) -> ControlServer:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._server.shutdown()
        self._server.server_close()
