"""A socketcand server (the ASCII protocol of linux-can/socketcand, raw mode) over a python-can bus.

Every TCP client gets its own python-can bus on the bridged channel (like a socket on a real
SocketCAN interface), so in raw mode it sees every other node's frames, and its frames reach every
other node. A client that opens the bus and stays in socketcand's BCM mode (no ``rawmode``) receives
nothing (no BCM subscriptions are implemented) but may ``send``: a send-only node such as the host's
heartbeat process. Protocol, as python-can's ``socketcand`` client speaks it:

    server: < hi >            client: < open can0 >      server: < ok >
    client: < rawmode >       server: < ok >
    server: < frame 180 1700000000.123456 0102030405060708 >     (id hex, 3 digits standard / 8 extended)
    server: < error 00000040 1700000000.123456 >                 (CAN error frame, error class)
    client: < send 100 2 1 0 >                                   (id hex, length, bytes hex)
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time

import can
from can.interfaces import virtual

log = logging.getLogger(__name__)
HANDSHAKE_GAP_S = 0.1  # the client reads "< ok >" with a bare recv(): keep frames out of that read
SEND_CHUNK_CHARS = 1024  # python-can's client reads 1024 bytes at a time: fewer frames split across reads


def frame_to_ascii(msg: can.Message) -> str:
    ts = msg.timestamp or time.time()
    if msg.is_error_frame:
        return f"< error {msg.arbitration_id & 0x1FFFFFFF:08X} {ts:.6f} >"
    can_id = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    return f"< frame {can_id} {ts:.6f} {bytes(msg.data[: msg.dlc]).hex().upper()} >"


def ascii_to_frame(command: str) -> can.Message | None:
    """Parse ``< send ID LEN B0 B1 ... >``; None if it is not a send command."""
    parts = command.strip("<> ").split()
    if len(parts) < 3 or parts[0] != "send":
        return None
    can_id = int(parts[1], 16)
    length = int(parts[2], 16)
    data = bytes(int(b, 16) for b in parts[3 : 3 + length])
    if len(data) != length or length > 8:
        raise ValueError(f"send: length {length} does not match {len(data)} data bytes")
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=len(parts[1]) > 3)


def _listen(bus: can.BusABC, on: bool) -> None:
    """Add (``on``) or remove a python-can virtual bus's receive queue on its channel: a removed queue
    gets no copies of other nodes' frames, while the bus can still send."""
    with virtual.channels_lock:
        if on and bus.queue not in bus.channel:
            bus.channel.append(bus.queue)
        elif not on and bus.queue in bus.channel:
            bus.channel.remove(bus.queue)


class _Session:
    def __init__(self, server: SocketcandServer, sock: socket.socket, addr: tuple) -> None:
        self.server = server
        self.sock = sock
        self.addr = addr
        self.bus: can.BusABC | None = None
        self.closed = threading.Event()
        self.raw = threading.Event()

    def run(self) -> None:
        try:
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.sock.sendall(b"< hi >")
            buf = ""
            while not self.closed.is_set():
                data = self.sock.recv(4096)
                if not data:
                    break
                buf += data.decode("ascii", errors="replace")
                while True:
                    start = buf.find("<")
                    end = buf.find(">", start + 1)
                    if start < 0 or end < 0:
                        break
                    self._command(buf[start : end + 1])
                    buf = buf[end + 1 :]
        except OSError as exc:
            log.info("socketcand client %s: %s", self.addr, exc)
        finally:
            self.close()

    def _command(self, command: str) -> None:
        words = command.strip("<> ").split()
        if not words:
            return
        verb = words[0]
        if verb == "open":
            if len(words) < 2 or words[1] != self.server.channel_name:
                self.sock.sendall(b"< error could not open bus >")
                return
            if self.bus is not None:
                self.sock.sendall(b"< ok >")
                return
            self.bus = can.Bus(
                interface="virtual", channel=self.server.bus_channel, receive_own_messages=False
            )
            _listen(self.bus, False)  # BCM mode: send only, no frame is even queued for this client
            self.sock.sendall(b"< ok >")
        elif verb == "rawmode":
            if self.bus is None:
                self.sock.sendall(b"< error no bus open >")
                return
            if self.raw.is_set():
                self.sock.sendall(b"< ok >")
                return
            _listen(self.bus, True)
            self.raw.set()
            self.sock.sendall(b"< ok >")
            threading.Thread(target=self._forward, name=f"socketcand-tx-{self.addr[1]}", daemon=True).start()
        elif verb == "send" and self.bus is not None:
            try:
                msg = ascii_to_frame(command)
            except ValueError as exc:
                # no reply: python-can's client would read "< error ... >" as an error frame and fail
                log.warning("socketcand client %s: bad command %r: %s", self.addr, command, exc)
                return
            if msg is not None:
                self.bus.send(msg)
        elif verb == "echo":
            self.sock.sendall(b"< echo >")

    def _forward(self) -> None:
        time.sleep(HANDSHAKE_GAP_S)
        bus = self.bus
        try:
            while not self.closed.is_set() and bus is not None:
                msg = bus.recv(0.05)
                if msg is None:
                    continue
                chunk = frame_to_ascii(msg)
                while len(chunk) < SEND_CHUNK_CHARS - 64 and (more := bus.recv(0.0)) is not None:
                    chunk += frame_to_ascii(more)
                self.sock.sendall(chunk.encode("ascii"))
        except (OSError, can.CanError) as exc:
            log.info("socketcand client %s gone: %s", self.addr, exc)
        finally:
            self.close()

    def close(self) -> None:
        if self.closed.is_set():
            return
        self.closed.set()
        with contextlib.suppress(OSError):
            self.sock.close()
        if self.bus is not None:
            _listen(self.bus, True)  # python-can's shutdown removes the queue from the channel
            self.bus.shutdown()
        self.server._forget(self)


class SocketcandServer:
    """Serve python-can virtual channel ``bus_channel`` as socketcand channel ``channel_name``."""

    def __init__(
        self, bus_channel: str, host: str = "127.0.0.1", port: int = 29536, channel_name: str = "can0"
    ) -> None:
        self.bus_channel = bus_channel
        self.channel_name = channel_name
        self._listener = socket.create_server((host, port))
        self.host, self.port = self._listener.getsockname()[:2]
        self._sessions: set[_Session] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._accept, name="socketcand-accept", daemon=True)

    def start(self) -> SocketcandServer:
        self._thread.start()
        return self

    def _accept(self) -> None:
        self._listener.settimeout(0.2)
        while not self._stop.is_set():
            try:
                sock, addr = self._listener.accept()
            except TimeoutError:
                continue
            except OSError as exc:  # e.g. ECONNABORTED: a client gone before accept; keep serving
                if self._stop.is_set():
                    break
                log.warning("socketcand accept failed: %s", exc)
                time.sleep(0.01)
                continue
            session = _Session(self, sock, addr)
            with self._lock:
                self._sessions.add(session)
            threading.Thread(target=session.run, name=f"socketcand-rx-{addr[1]}", daemon=True).start()

    def _forget(self, session: _Session) -> None:
        with self._lock:
            self._sessions.discard(session)

    @property
    def client_count(self) -> int:
        with self._lock:
            return len(self._sessions)

    def stop(self) -> None:
        self._stop.set()
        self._listener.close()
        with self._lock:
            sessions = list(self._sessions)
        for s in sessions:
            s.close()
        self._thread.join(timeout=1.0)
