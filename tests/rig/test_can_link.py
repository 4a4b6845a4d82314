"""CanLink on real python-can virtual buses: configuration resolution, reader supervision, frame
listeners; and the ThreadHeartbeat (rig.drivers.heartbeat) that sends through it."""

from __future__ import annotations

import threading
import time

import can
import pytest
from pzdrig.rig.drivers.heartbeat import ThreadHeartbeat
from pzdrig.rig.link.can_link import CanLink
from pzdrig.rig.link.errors import LinkError
from rig_helpers import recv_id


class FaultRecorder:
    def __init__(self) -> None:
        self.faults: list[tuple[str, str, float | None]] = []
        self.event = threading.Event()

    def __call__(self, code: str, reason: str, value: float | None) -> None:
        self.faults.append((code, reason, value))
        self.event.set()

    def wait_for(self, code: str, timeout_s: float = 2.0) -> tuple[str, str, float | None]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for fault in self.faults:
                if fault[0] == code:
                    return fault
            time.sleep(0.005)
        raise AssertionError(f"no fault {code}; got {self.faults}")


def test_python_can_environment_configuration_is_honoured(monkeypatch, channel, peer):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", channel)
    link = CanLink({})  # nothing explicit: python-can resolves interface and channel itself
    link.open()
    try:
        assert channel in link.channel_info
        link.send_signals("ESTOP", {"estop_magic": 0xA5, "estop_source": 0})
        assert bytes(recv_id(peer, 0x080).data) == b"\xa5\x00"
    finally:
        link.close()


def test_explicit_kwargs_override_environment(monkeypatch, channel, peer):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "some-other-channel")
    link = CanLink({"channel": channel})
    link.open()
    try:
        link.send_signals("ESTOP", {"estop_magic": 0xA5, "estop_source": 0})
        assert bytes(recv_id(peer, 0x080).data) == b"\xa5\x00"
    finally:
        link.close()


def test_unknown_interface_is_a_clear_error():
    with pytest.raises(Exception, match="no-such-interface"):
        CanLink({"interface": "no-such-interface", "channel": "x"}).open()


def test_heartbeat_counts_and_carries_host_state(channel, peer):
    link = CanLink({"interface": "virtual", "channel": channel})
    link.open()
    heartbeat = ThreadHeartbeat(link, period_s=0.01)
    heartbeat.host_state = 1
    heartbeat.start()
    try:
        frames = [recv_id(peer, 0x100) for _ in range(6)]
        heartbeat.feed(2)  # the next beats carry the new state
        recv_id(peer, 0x100)
        later = recv_id(peer, 0x100)
    finally:
        heartbeat.stop()
        link.close()
    counters = [frame.data[0] for frame in frames]
    assert all((b - a) & 0xFF == 1 for a, b in zip(counters, counters[1:], strict=False))
    assert {frame.data[1] for frame in frames} == {1}
    assert later.data[1] == 2
    assert all(len(frame.data) == 2 for frame in frames)
    assert 0.0 < heartbeat.max_interval_s < 1.0


def test_heartbeat_needs_an_open_link(channel):
    with pytest.raises(LinkError, match="not open"):
        ThreadHeartbeat(CanLink({"interface": "virtual", "channel": channel})).start()


def test_heartbeat_that_dies_is_heartbeat_dead(channel, peer):
    faults = FaultRecorder()
    link = CanLink({"interface": "virtual", "channel": channel}, on_fault=faults)
    link.open()
    heartbeat = ThreadHeartbeat(link, period_s=0.01, on_fault=faults)
    heartbeat.host_state = 256  # beyond the DBC's 8-bit host_state: cantools refuses to encode it
    heartbeat.start()
    try:
        code, reason, _ = faults.wait_for("HEARTBEAT_DEAD")
        assert "heartbeat thread died" in reason and "256" in reason
        deadline = time.monotonic() + 1.0
        while heartbeat.alive and time.monotonic() < deadline:
            time.sleep(0.005)
        assert not heartbeat.alive
        assert link.reader_alive  # the link itself is fine
    finally:
        heartbeat.stop()
        link.close()


def test_failed_heartbeat_sends_are_one_bus_error_and_the_heartbeat_goes_on(channel, peer):
    class FailingHeartbeatSends(CanLink):
        failures = 5

        def send(self, message, timeout=0.1, *, report=True):
            if message.arbitration_id == 0x100 and self.failures > 0:
                self.failures -= 1
                raise LinkError("sending 0x100 failed: bus-off")
            return super().send(message, timeout, report=report)

    faults = FaultRecorder()
    link = FailingHeartbeatSends({"interface": "virtual", "channel": channel}, on_fault=faults)
    link.open()
    heartbeat = ThreadHeartbeat(link, period_s=0.01, on_fault=faults)
    heartbeat.start()
    try:
        first = recv_id(peer, 0x100)  # after the five failures it beats again
        assert heartbeat.alive
    finally:
        heartbeat.stop()
        link.close()
    assert [f[0] for f in faults.faults] == ["BUS_ERROR"]
    assert "heartbeat send failed" in faults.faults[0][1] and "bus-off" in faults.faults[0][1]
    assert first.data[0] == 5  # the counter went on over the failed beats


def test_frames_go_to_subscriber_and_listeners(channel, peer):
    link = CanLink({"interface": "virtual", "channel": channel})
    buffered = can.BufferedReader()
    got: list[tuple[bytes, float]] = []
    link.subscribe(0x200, lambda message, t: got.append((bytes(message.data), t)))
    link.add_frame_listener(buffered)
    link.open()
    try:
        peer.send(can.Message(arbitration_id=0x200, data=bytes(8), is_extended_id=False))
        link.send_signals("HYDRAULICS_CMD", {"hydraulics_enable": 0, "hydraulics_key": 0})
        logged = [buffered.get_message(1.0), buffered.get_message(1.0)]
    finally:
        link.close()
    assert got and got[0][0] == bytes(8)
    assert sorted(m.arbitration_id for m in logged) == [0x101, 0x200]  # received and sent traffic



def test_a_prebuilt_frame_sent_twice_is_logged_twice_each_at_its_own_send_time(channel, peer):
    """The driver sends pre-built frames (HOLD, STREAM, ...) again and again: each send is logged with
    the time of that send, never the first one's (a replay orders commands by these stamps)."""
    link = CanLink({"interface": "virtual", "channel": channel})
    buffered = can.BufferedReader()
    link.add_frame_listener(buffered)
    link.open()
    frame = link.encode("HYDRAULICS_CMD", {"hydraulics_enable": 0, "hydraulics_key": 0})
    try:
        before = time.time()
        link.send_logged(frame)
        time.sleep(0.05)
        middle = time.time()
        link.send_logged(frame)
        logged = [buffered.get_message(1.0), buffered.get_message(1.0)]
    finally:
        link.close()
    assert all(m is not None and m.arbitration_id == 0x101 for m in logged)
    assert before <= logged[0].timestamp <= middle <= logged[1].timestamp

def test_exception_in_subscriber_kills_reader_and_is_reported(channel, peer):
    faults = FaultRecorder()
    link = CanLink({"interface": "virtual", "channel": channel}, on_fault=faults)

    def broken(message, host_time_s):
        raise ZeroDivisionError("broken decoder")

    link.subscribe(0x180, broken)
    link.open()
    heartbeat = ThreadHeartbeat(link, on_fault=faults)
    heartbeat.start()
    try:
        peer.send(can.Message(arbitration_id=0x180, data=bytes(8), is_extended_id=False))
        code, reason, _ = faults.wait_for("READER_DEAD")
        assert "ZeroDivisionError" in reason and "broken decoder" in reason
        assert not link.reader_alive
        # no heartbeat without a reader: the rig firmware will stop the actuator by itself
        time.sleep(0.05)
        while peer.recv(timeout=0) is not None:
            pass
        assert peer.recv(timeout=0.1) is None
        assert not heartbeat.alive
        assert not link.check_reader()  # the watchdog sees it too, and does not report it again
    finally:
        heartbeat.stop()
        link.close()
    assert [f[0] for f in faults.faults].count("READER_DEAD") == 1


def test_exception_in_frame_listener_is_reported_and_reader_goes_on(channel, peer):
    faults = FaultRecorder()
    link = CanLink({"interface": "virtual", "channel": channel}, on_fault=faults)
    got = threading.Event()
    link.subscribe(0x201, lambda message, t: got.set())
    buffered = can.BufferedReader()

    class Exploding(can.Listener):
        def on_message_received(self, msg: can.Message) -> None:
            raise OSError("disk full")

    link.open()
    link.add_frame_listener(Exploding())
    link.add_frame_listener(buffered)
    try:
        peer.send(can.Message(arbitration_id=0x200, data=bytes(8), is_extended_id=False))
        code, reason, _ = faults.wait_for("LISTENER_ERROR")
        assert "disk full" in reason and "OSError" in reason
        peer.send(can.Message(arbitration_id=0x201, data=bytes(8), is_extended_id=False))
        assert got.wait(1.0)  # the reader is alive: a listener is not the reader
        assert link.reader_alive
        assert link.flush_frame_listeners(1.0)
        logged = [buffered.get_message(0.1), buffered.get_message(0.1)]
    finally:
        link.close()
    assert [m.arbitration_id for m in logged] == [0x200, 0x201]  # the other listener got both, in order
    assert [f[0] for f in faults.faults] == ["LISTENER_ERROR"]  # raised once, then removed; no READER_DEAD


def test_slow_frame_listener_does_not_stretch_the_heartbeat(channel, peer):
    """A listener that sleeps 50 ms per frame, fed by our own sends and by received traffic, while the
    peer timestamps every HEARTBEAT it receives: the intervals stay near the 20 ms period, and neither
    ``send_logged`` nor the reader's dispatch to the subscriber waits for the listener."""
    faults = FaultRecorder()
    link = CanLink({"interface": "virtual", "channel": channel}, on_fault=faults)
    heartbeat = ThreadHeartbeat(link, period_s=0.02, on_fault=faults)
    seen: list[int] = []

    class Slow(can.Listener):
        def on_message_received(self, msg: can.Message) -> None:
            time.sleep(0.05)
            seen.append(msg.arbitration_id)

    handled: list[float] = []
    link.subscribe(0x200, lambda message, t: handled.append(t))
    link.add_frame_listener(Slow())
    link.open()
    heartbeat_times: list[float] = []
    frames_to_listener = 0
    try:
        heartbeat.start()
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            link.send_signals("HYDRAULICS_CMD", {"hydraulics_enable": 0, "hydraulics_key": 0})
            peer.send(can.Message(arbitration_id=0x200, data=bytes(8), is_extended_id=False))
            frames_to_listener += 2
            while (message := peer.recv(timeout=0)) is not None:
                if message.arbitration_id == 0x100:
                    heartbeat_times.append(message.timestamp)
            time.sleep(0.002)
        backlog = frames_to_listener - len(seen)
        deadline = time.monotonic() + 0.5
        while len(handled) < frames_to_listener // 2 and time.monotonic() < deadline:
            time.sleep(0.005)
        handled_count = len(handled)
    finally:
        heartbeat.stop()
        link.close()
    intervals = [b - a for a, b in zip(heartbeat_times, heartbeat_times[1:], strict=False)]
    assert len(intervals) >= 30
    assert max(intervals) < 0.040, f"heartbeat interval {max(intervals) * 1e3:.1f} ms with a slow listener"
    assert backlog > 10  # the listener really was behind while the heartbeat kept its period
    assert handled_count == frames_to_listener // 2  # the reader kept up with the received frames
    assert 0x101 in seen and 0x200 in seen  # it got both our sent and the received frames
    assert faults.faults == []


def test_bus_failing_under_the_reader_is_bus_error_and_reader_dead(channel):
    faults = FaultRecorder()
    link = CanLink({"interface": "virtual", "channel": channel}, on_fault=faults)
    link.open()
    try:
        link._bus.shutdown()  # the interface goes away under the reader (like a pulled USB adapter)
        faults.wait_for("READER_DEAD")
        assert "BUS_ERROR" in [f[0] for f in faults.faults]
    finally:
        link.close()


def test_watchdog_notices_a_reader_that_ended_without_reporting(channel):
    class QuietlyEndingReader(CanLink):
        def _read_loop(self) -> None:  # ends without any exception
            return

    faults = FaultRecorder()
    link = QuietlyEndingReader({"interface": "virtual", "channel": channel}, on_fault=faults)
    link.open()
    heartbeat = ThreadHeartbeat(link, on_fault=faults)
    heartbeat.start()
    try:
        assert "watchdog" in faults.wait_for("READER_DEAD")[1]
    finally:
        heartbeat.stop()
        link.close()
    assert [f[0] for f in faults.faults] == ["READER_DEAD"]


def test_error_frame_is_bus_error(channel, peer):
    faults = FaultRecorder()
    link = CanLink({"interface": "virtual", "channel": channel}, on_fault=faults)
    link.open()
    try:
        peer.send(can.Message(arbitration_id=0x20000040, is_error_frame=True, data=bytes(8)))
        code, reason, _ = faults.wait_for("BUS_ERROR")
        assert "error frame" in reason
        assert link.reader_alive  # an error frame is a fault, not a reader death
    finally:
        link.close()


def test_close_is_idempotent_and_quiet(channel):
    faults = FaultRecorder()
    link = CanLink({"interface": "virtual", "channel": channel}, on_fault=faults)
    link.open()
    heartbeat = ThreadHeartbeat(link, period_s=0.01, on_fault=faults)
    heartbeat.start()
    link.close()  # under a running heartbeat: it ends by itself, an orderly end
    link.close()
    deadline = time.monotonic() + 1.0
    while heartbeat.alive and time.monotonic() < deadline:
        time.sleep(0.005)
    heartbeat.stop()
    heartbeat.stop()
    assert faults.faults == []
    assert not link.reader_alive and not heartbeat.alive


def test_can_logger_records_received_and_sent_frames(channel, peer, tmp_path):
    path = tmp_path / "traffic.asc"
    link = CanLink({"interface": "virtual", "channel": channel})
    logger = can.Logger(str(path))
    link.add_frame_listener(logger)
    got = threading.Event()
    link.subscribe(0x180, lambda message, t: got.set())
    link.open()
    try:
        link.send_signals("ESTOP", {"estop_magic": 0xA5, "estop_source": 1})
        peer.send(can.Message(arbitration_id=0x180, data=bytes(range(8)), is_extended_id=False))
        assert got.wait(1.0)
        time.sleep(0.05)  # the listener runs after the subscriber
    finally:
        link.close()
        logger.stop()
    frames = [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(path))]
    assert (0x080, b"\xa5\x01") in frames and (0x180, bytes(range(8))) in frames


def test_listeners_get_every_frame_across_close_and_reopen(channel, peer):
    link = CanLink({"interface": "virtual", "channel": channel})
    buffered = can.BufferedReader()
    link.add_frame_listener(buffered)
    for round_index in range(2):
        link.open()
        try:
            for _ in range(5):
                link.send_signals("HYDRAULICS_CMD", {"hydraulics_enable": 0, "hydraulics_key": 0})
        finally:
            link.close()  # queued frames are delivered before close() returns
        frames = []
        while (message := buffered.get_message(0.0)) is not None:
            frames.append(message)
        assert len(frames) == 5, f"round {round_index}: {len(frames)} frames"
        assert all(m.arbitration_id == 0x101 and m.timestamp > 0 for m in frames)
