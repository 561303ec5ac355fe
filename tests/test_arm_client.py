"""ArmClient names the fault that stopped the arm, not whatever the bridge said after it; it takes only the present
bridge's states and its own targets' answers."""
import pytest

from ecs_runtime import channels, ecs_lcm
from ecs_runtime.arm_client import ArmClient, ArmClientError, tare_records
from ecs_runtime.bus import now_utime, open_bus
from ecs_runtime.clock import WallClock


def fault(code, latched, message):
    msg = ecs_lcm.fault_t()
    msg.utime, msg.source, msg.code, msg.latched, msg.message = now_utime(), "firmware_bridge", code, latched, message
    msg.severity = msg.SEVERITY_ERROR if latched else msg.SEVERITY_INFO
    return msg.encode()


def state(utime=None, guard=ecs_lcm.robot_state_t.GUARD_FAULT, x=0.0, **fields):
    msg = ecs_lcm.robot_state_t()
    msg.utime = now_utime() if utime is None else utime
    msg.guard_state = guard
    msg.ee_position_m = [x, 0.0, 0.3]
    msg.ee_quaternion_wxyz = [1.0, 0.0, 0.0, 0.0]
    for name, value in fields.items():
        setattr(msg, name, value)
    return msg.encode()


def faulted_state():
    return state()


def deliver(bus, *messages):
    for channel, data in messages:
        bus.publish(channel, data)
    while bus.handle_timeout(0) > 0:
        pass


def test_the_error_names_the_latched_fault_not_the_all_clear_after_it():
    bus = open_bus("memq://")
    client = ArmClient(bus, max_step_m=0.01, max_step_rad=0.05)
    F = ecs_lcm.fault_t
    deliver(bus, (channels.FAULT, fault(F.FAULT_ARM_LINK_LOST, True, "no arm state for 91 ms")),
            (channels.FAULT, fault(F.FAULT_CLEARED, False, "arm link back; re-arm to move")),
            (channels.ROBOT_STATE, faulted_state()))
    with pytest.raises(ArmClientError, match="bridge fault: no arm state for 91 ms"):
        client._check()


def test_without_a_fault_message_the_error_says_so():
    bus = open_bus("memq://")
    client = ArmClient(bus, max_step_m=0.01, max_step_rad=0.05)
    deliver(bus, (channels.ROBOT_STATE, faulted_state()))
    with pytest.raises(ArmClientError, match="no fault message received"):
        client._check()


def test_a_malformed_message_is_dropped_and_counted():
    bus = open_bus("memq://")
    client = ArmClient(bus, max_step_m=0.01, max_step_rad=0.05)
    deliver(bus, (channels.ROBOT_STATE, faulted_state()[:12]), (channels.FAULT, b"\x00" * 31))
    assert client.state is None and client.faults == []
    assert client.mirror.malformed.counts == {channels.ROBOT_STATE: 1, channels.FAULT: 1}


def test_a_replayed_state_or_fault_is_not_the_arm():
    """States and faults of another time (a log replayed onto the bus) are dropped; so is a state older than the
    last one taken."""
    bus = open_bus("memq://")
    client = ArmClient(bus, max_step_m=0.01, max_step_rad=0.05)
    armed = ecs_lcm.robot_state_t.GUARD_ARMED
    now = now_utime()
    deliver(bus, (channels.ROBOT_STATE, state(now, armed, x=0.5)),
            (channels.ROBOT_STATE, state(now - 60_000_000, armed, x=0.2)),
            (channels.ROBOT_STATE, state(now - 1000, armed, x=0.3)))
    assert client.state.ee_position_m[0] == 0.5
    old = ecs_lcm.fault_t.decode(fault(ecs_lcm.fault_t.FAULT_ARM_LINK_LOST, True, "an old run's fault"))
    old.utime = now - 60_000_000
    deliver(bus, (channels.FAULT, old.encode()))
    assert client.faults == [] and client.mirror.dropped(channels.ROBOT_STATE) == 2


def test_a_target_is_answered_only_by_its_own_acceptance_or_rejection():
    """Someone else's rejected target (unsigned, replayed, another session's) bumps num_rejected; that is no answer
    to ours."""
    bus = open_bus("memq://")
    client = ArmClient(bus, max_step_m=0.01, max_step_rad=0.05)
    armed, sid = ecs_lcm.robot_state_t.GUARD_ARMED, client.session_id
    deliver(bus, (channels.ROBOT_STATE, state(guard=armed, session_id=sid, last_accepted_seq=3, num_rejected=7,
                                              last_rejected_seq=0)))
    assert not client.answered(4)
    deliver(bus, (channels.ROBOT_STATE, state(guard=armed, session_id=sid + 1, last_accepted_seq=9,
                                              last_rejected_seq=9)))
    assert not client.answered(4)
    deliver(bus, (channels.ROBOT_STATE, state(guard=armed, session_id=sid, last_accepted_seq=3, last_rejected_seq=4)))
    assert client.answered(4) and not client.answered(5)


class _FastClock(WallClock):
    """The wall clock with its seconds 1000x as fast: a wait of 5 s of it is 5 ms."""

    def now_s(self) -> float:
        return 1000.0 * super().now_s()


def _fake_bridge(bus, records: int):
    """The bridge at the protocol, driven from the client's check hook (one call per wait): a disarmed state first,
    then up to `records` raw F/T records, one a call, and an armed state for the session an arm request names.
    Returns how many records it had published when each arm request came, and the hook."""
    published, requests, started = [0], [], []

    def on_request(_channel, data):
        req = ecs_lcm.bridge_request_t.decode(data)
        if req.request == req.REQUEST_ARM:
            requests.append(published[0])
            bus.publish(channels.ROBOT_STATE, state(guard=ecs_lcm.robot_state_t.GUARD_ARMED,
                                                    session_id=req.session_id))

    def tick():
        if not started:
            started.append(bus.publish(channels.ROBOT_STATE, state(guard=ecs_lcm.robot_state_t.GUARD_DISARMED)))
        elif published[0] < records:
            msg = ecs_lcm.wrench_t()
            msg.utime, msg.kind, msg.frame = now_utime(), msg.KIND_RAW, "ft_sensor"
            bus.publish(channels.WRENCH_RAW, msg.encode())
            published[0] += 1

    bus.subscribe(channels.BRIDGE_REQUEST, on_request)
    return requests, tick


def test_arming_waits_for_the_records_of_the_bridges_force_tare():
    bus = open_bus("memq://")
    requests, tick = _fake_bridge(bus, records=100)
    client = ArmClient(bus, 0.01, 0.05, clock=_FastClock(), check=tick, key=b"k" * 32, tare_records=7)
    client.arm()
    assert len(requests) == 1 and requests[0] >= 7  # asked once the bridge had published the tare's records
    assert client.state.guard_state == ecs_lcm.robot_state_t.GUARD_ARMED
    assert channels.WRENCH_RAW not in client.mirror._channels  # not followed (1 kHz) once armed


def test_arming_without_the_force_tares_records_says_so_and_asks_nothing():
    bus = open_bus("memq://")
    requests, tick = _fake_bridge(bus, records=2)
    client = ArmClient(bus, 0.01, 0.05, clock=_FastClock(), check=tick, key=b"k" * 32, tare_records=7)
    with pytest.raises(ArmClientError, match=r"no force tare: 2 of the 7 raw F/T records .* in 5 s"):
        client.arm()
    assert requests == []


def test_the_tare_records_follow_the_bridges_decimation():
    from ecs_runtime.config import EcsConfig, load_config
    bridge = load_config(EcsConfig, overrides=("bridge.tare_samples=50", "bridge.wrench_decimation=4")).bridge
    assert tare_records(bridge) == 13  # 50 records, one in 4 published: the 13th published completes them
