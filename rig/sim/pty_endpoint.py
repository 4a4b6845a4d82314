"""Serve a ``LineEndpoint`` on a pseudo-terminal (standalone mode).

The sim keeps the master side; the host opens the slave path (``/dev/pts/N``) with pyserial. When the
host closes the slave (all slave descriptors gone), poll() reports POLLHUP: the amplifier hangs up
(0 V, OFF), and the pty stays available for the next open.
"""

from __future__ import annotations

import os
import select
import threading
import tty

from pzdrig.rig.sim.amplifier_device import LineEndpoint


class PtyEndpoint:
    def __init__(self, endpoint: LineEndpoint) -> None:
        self.endpoint = endpoint
        self.master_fd, slave_fd = os.openpty()
        tty.setraw(slave_fd)
        self.path = os.ttyname(slave_fd)
        os.close(slave_fd)  # the host opens it by path; POLLHUP while nobody has it open
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sim-amplifier-pty", daemon=True)
        self.connected = False

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        os.close(self.master_fd)

    def _run(self) -> None:
        poller = select.poll()
        poller.register(self.master_fd, select.POLLIN | select.POLLHUP | select.POLLERR)
        while not self._stop.is_set():
            events = poller.poll(20)
            if not events:
                continue
            _, mask = events[0]
            if mask & select.POLLIN:
                try:
                    data = os.read(self.master_fd, 4096)
                except OSError:
                    data = b""
                if data:
                    self.connected = True
                    reply = self.endpoint.feed(data)
                    if reply:
                        os.write(self.master_fd, reply)
                    continue
            if mask & (select.POLLHUP | select.POLLERR):
                if self.connected:
                    self.connected = False
                self.endpoint.hangup() if self._needs_hangup() else None
                self._stop.wait(0.02)

    def _needs_hangup(self) -> bool:
        amp = self.endpoint.amplifier
        return amp.output_on or amp.setpoint_v != 0.0
