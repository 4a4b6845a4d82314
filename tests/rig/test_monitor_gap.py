"""A SAMPLE without its SAMPLE_MONITOR frame, through the Rig facade on a real virtual bus: the test's
peer plays the rig controller's wire (RIG_STATUS beacon, the SAMPLE and SAMPLE_MONITOR frames it
chooses). One missing monitor frame is a recorded MONITOR_GAP with NaN monitor values and no trip;
MONITOR_LOST_SAMPLES in a row trip MONITOR_LOST (actuator ramp to neutral)."""

from __future__ import annotations

import math
import time

import can
import pytest
from pzdrig.rig.config import CanConfig, RigConfig, RigLimits
from pzdrig.rig.monitor_watch import MONITOR_LOST_SAMPLES
from pzdrig.rig.rig import Rig
from rig_helpers import AmplifierResponder, StatusBeacon, recv_id, wait_until


def sample(counter: int) -> can.Message:
    return can.Message(arbitration_id=0x180, data=counter.to_bytes(2, "little") + bytes(6), is_extended_id=False)


def monitor(counter: int, voltage_v: float) -> can.Message:
    data = counter.to_bytes(2, "little") + round(voltage_v * 100).to_bytes(2, "little", signed=True) + bytes(4)
    return can.Message(arbitration_id=0x181, data=data, is_extended_id=False)



@pytest.fixture
def rig(channel, peer):
    beacon = StatusBeacon(peer)
    amplifier = AmplifierResponder()
    config = RigConfig(can=CanConfig(interface="virtual", channel=channel), amplifier_url=amplifier.port,
                       sample_rate_hz=100, limits=RigLimits(stale_sample_min_s=0.5, status_timeout_s=0.5,
                                                            frozen_sensor_samples=0))
    r = Rig.from_config(config)
    r.connect()
    assert recv_id(peer, 0x111).data[2] & 0x02  # connect: SAMPLE_CONFIG with monitor_enable (bit 17)
    yield r
    r.close()
    beacon.close()
    amplifier.close()


def test_one_missing_monitor_frame_is_recorded_without_a_trip(rig, peer):
    got = []
    heard = []
    rig.add_sample_listener(got.append)
    rig.add_fault_listener(heard.append)
    for counter in range(3):
        peer.send(monitor(counter, 10.0 + counter))
        peer.send(sample(counter))
    peer.send(sample(3))  # its monitor frame is lost
    peer.send(monitor(4, 14.0))
    peer.send(sample(4))
    wait_until(lambda: len(got) == 5)
    assert [s.stack_voltage_v for s in got[:3]] == pytest.approx([10.0, 11.0, 12.0])
    assert math.isnan(got[3].stack_voltage_v) and math.isnan(got[3].displacement_setpoint_m)
    assert got[4].stack_voltage_v == pytest.approx(14.0)
    gaps = [f for f in rig.faults if f.code == "MONITOR_GAP"]
    assert len(gaps) == 1 and gaps[0].value == 3.0 and "SAMPLE 3" in gaps[0].reason
    assert [f.code for f in heard] == ["MONITOR_GAP"]  # the fault listeners hear it
    assert not rig.interlocks.tripped and rig.link_health()["monitor_gaps"] == 1
    time.sleep(0.1)
    sent = list(iter(lambda: peer.recv(timeout=0.0), None))  # what the Rig sent since connect
    assert sent and all(m.arbitration_id != 0x110 for m in sent)  # heartbeats only: no hold, no ramp


def test_many_missing_monitor_frames_in_a_row_trip_monitor_lost(rig, peer):
    peer.send(monitor(0, 5.0))
    peer.send(sample(0))
    for counter in range(1, MONITOR_LOST_SAMPLES + 1):
        peer.send(sample(counter))
    wait_until(lambda: any(f.code == "MONITOR_LOST" for f in rig.faults))
    lost = next(f for f in rig.faults if f.code == "MONITOR_LOST")
    assert f"limit {MONITOR_LOST_SAMPLES - 1}" in lost.reason and rig.interlocks.tripped
    assert recv_id(peer, 0x110).data[0] & 0x0F == 3  # ramp to neutral
    assert [f.code for f in rig.faults].count("MONITOR_GAP") == 1  # one record per run of missing frames


def test_monitor_off_gives_nan_without_gaps(rig, peer):
    got = []
    rig.add_sample_listener(got.append)
    rig.configure_sampling(100, monitor=False)
    assert recv_id(peer, 0x111).data[2] & 0x02 == 0
    for counter in range(5):
        peer.send(sample(counter))
    wait_until(lambda: len(got) == 5)
    assert all(math.isnan(s.stack_voltage_v) for s in got) and rig.faults == []
