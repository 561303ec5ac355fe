"""The one way a process reads the bus: the newest message of the clock's present, decoded once when read; every
one to a keeper; replays and malformed datagrams dropped and counted, never raised."""
import logging

import pytest

from ecs_runtime import channels, ecs_lcm, mirror
from ecs_runtime.bus import now_utime, open_bus
from ecs_runtime.clock import WallClock
from ecs_runtime.mirror import BusMirror


def make():
    bus = open_bus("memq://")
    return bus, BusMirror(bus, WallClock(), channels.MalformedReport(logging.getLogger("test")))


def deliver(bus, channel, *messages):
    for m in messages:
        bus.publish(channel, m if isinstance(m, bytes) else m.encode())
    while bus.handle_timeout(0) > 0:
        pass


def heartbeat(utime, seq=0, process="ecs-sim"):
    msg = ecs_lcm.heartbeat_t()
    msg.utime, msg.seq, msg.process = utime, seq, process
    return msg


@pytest.mark.parametrize("channel", sorted(set(channels.MESSAGE_TYPES)))
def test_every_message_type_leads_with_its_stamp(channel):
    """What the mirror reads before decoding: the type's fingerprint, then utime (every lcmtype's first field)."""
    msg = channels.MESSAGE_TYPES[channel]()
    msg.utime = 1_234_567
    fingerprint, utime = mirror._HEADER.unpack_from(msg.encode())
    assert fingerprint == type(msg)._get_packed_fingerprint() and utime == 1_234_567


def test_the_newest_is_decoded_once_when_read(monkeypatch):
    bus, m = make()
    m.follow(channels.HEARTBEAT)
    decodes = []
    real = channels.decode_as
    monkeypatch.setattr(channels, "decode_as", lambda *a: decodes.append(a[2]) or real(*a))
    now = now_utime()
    deliver(bus, channels.HEARTBEAT, *[heartbeat(now + i, seq=i) for i in range(50)])
    assert decodes == []
    assert m.latest(channels.HEARTBEAT).seq == 49 and m.latest(channels.HEARTBEAT).seq == 49
    assert decodes == [channels.HEARTBEAT] and m.arrived_s(channels.HEARTBEAT) <= WallClock().now_s()


def test_stamps_decide_what_is_taken():
    bus, m = make()
    kept = {"present": [], "any": []}
    m.follow(channels.HEARTBEAT)  # ordered
    m.follow(channels.FAULT, keep=lambda r: kept["present"].append(r.msg.utime), stamps="present")
    now = now_utime()
    deliver(bus, channels.HEARTBEAT, heartbeat(now, 1), heartbeat(now - 60_000_000, 2), heartbeat(now - 1_000, 3))
    assert m.latest(channels.HEARTBEAT).seq == 1 and m.dropped(channels.HEARTBEAT) == 2  # replayed; out of order
    faults = [ecs_lcm.fault_t() for _ in range(3)]
    for f, utime in zip(faults, (now, now - 1_000, now - 60_000_000)):
        f.utime = utime
    deliver(bus, channels.FAULT, *faults)
    assert kept["present"] == [now, now - 1_000] and m.dropped(channels.FAULT) == 1
    m.follow(channels.TWIN_CLOCK, keep=lambda r: kept["any"].append(r.msg.utime), stamps="any")
    tick = ecs_lcm.twin_clock_t()
    tick.utime = 5  # another process's clock: taken as it is
    deliver(bus, channels.TWIN_CLOCK, tick)
    assert kept["any"] == [5]


def test_a_malformed_newest_leaves_the_last_one_read():
    """A newer message supersedes an unread older one; if it then fails to decode, the newest one decoded before
    stays (a message that is well-formed only up to its stamp is a sender's fault: reported, never raised)."""
    bus, m = make()
    m.follow(channels.ROBOT_STATE)
    now = now_utime()
    good = ecs_lcm.robot_state_t()
    good.utime, good.session_id = now, 7
    bad = bytearray(good.encode())
    bad[8:16] = (now + 1).to_bytes(8, "big")  # a later stamp ...
    deliver(bus, channels.ROBOT_STATE, good)
    assert m.latest(channels.ROBOT_STATE).session_id == 7
    deliver(bus, channels.ROBOT_STATE, bytes(bad[:40]))  # ... on a truncated body
    assert m.latest(channels.ROBOT_STATE).session_id == 7
    assert m.dropped(channels.ROBOT_STATE) == 1 and m.malformed.counts == {channels.ROBOT_STATE: 1}
    deliver(bus, channels.ROBOT_STATE, b"\x00" * 7, b"\x01" * 31)  # too short; another type's fingerprint
    assert m.dropped(channels.ROBOT_STATE) == 3


def test_a_cloud_must_hold_its_points():
    bus, m = make()
    m.follow(channels.CAMERA_CLOUD)
    cloud = ecs_lcm.point_cloud_t()
    cloud.utime, cloud.num_points, cloud.num_bytes, cloud.data = now_utime(), 2, 13, bytes(13)
    deliver(bus, channels.CAMERA_CLOUD, cloud)
    assert m.latest(channels.CAMERA_CLOUD) is None and m.dropped(channels.CAMERA_CLOUD) == 1


def test_one_follower_per_channel_and_waits_on_the_clock():
    bus, m = make()
    m.follow(channels.HEARTBEAT)
    with pytest.raises(ValueError, match="followed already"):
        m.follow(channels.HEARTBEAT, stamps="any")
    assert m.wait_for(lambda: m.latest(channels.HEARTBEAT), 0.05) is None
    bus.publish(channels.HEARTBEAT, heartbeat(now_utime(), 9).encode())
    assert m.wait_for(lambda: m.latest(channels.HEARTBEAT), 1.0).seq == 9
    m.unfollow(channels.HEARTBEAT)
    m.follow(channels.HEARTBEAT, stamps="any")  # followed anew
