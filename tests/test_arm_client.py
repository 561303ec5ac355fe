"""ArmClient names the fault that stopped the arm, not whatever the bridge said after it."""
import pytest

from ecs_runtime import channels, ecs_lcm
from ecs_runtime.arm_client import ArmClient, ArmClientError
from ecs_runtime.bus import open_bus


def fault(code, latched, message):
    msg = ecs_lcm.fault_t()
    msg.source, msg.code, msg.latched, msg.message = "firmware_bridge", code, latched, message
    msg.severity = msg.SEVERITY_ERROR if latched else msg.SEVERITY_INFO
    return msg.encode()


def faulted_state():
    msg = ecs_lcm.robot_state_t()
    msg.guard_state = msg.GUARD_FAULT
    msg.ee_quaternion_wxyz = [1.0, 0.0, 0.0, 0.0]
    return msg.encode()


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
    assert client.malformed.counts == {channels.ROBOT_STATE: 1, channels.FAULT: 1}
