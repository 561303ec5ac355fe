"""Every LCM channel name in ecs, and the message type each carries.

This is the one place channel names are defined. firmware_bridge/include/ecs_bridge/channels.hpp mirrors the
bridge's subset as its defaults; tests/test_channels.py checks the two agree.
"""
from __future__ import annotations

from types import MappingProxyType

from ecs_runtime import ecs_lcm

# Arm and bridge (published by firmware_bridge unless noted).
ROBOT_STATE = "ECS_ROBOT_STATE"
EE_TARGET = "ECS_EE_TARGET"  # published by ecs-runtime / tools, read by the bridge
BRIDGE_REQUEST = "ECS_BRIDGE_REQUEST"  # arm / disarm / recover, read by the bridge

# Force/torque.
WRENCH_RAW = "ECS_WRENCH_RAW"  # bridge, from the NetFT box
WRENCH_FILTERED = "ECS_WRENCH_FILTERED"  # ecs-ft node

# Vision.
CAMERA_CLOUD = "ECS_CAMERA_CLOUD"  # camera node or the twin's depth camera
SCANNER_CLOUD = "ECS_SCANNER_CLOUD"  # high-fidelity scanner (labels and evaluation only)
SCANNER_REQUEST = "ECS_SCANNER_REQUEST"  # one scan per request

# The twin's arm link (bridge <-> ecs-sim), standing in for libfranka's UDP link to the Panda.
TWIN_ARM_SETPOINT = "ECS_TWIN_ARM_SETPOINT"
TWIN_ARM_STATE = "ECS_TWIN_ARM_STATE"
TWIN_CONTACT_TRUTH = "ECS_TWIN_CONTACT_TRUTH"  # physics ground truth, for evaluation only
TWIN_SCENE = "ECS_TWIN_SCENE"  # scrape scores and obstacle contact, for evaluation only
# Twin time: ecs-sim owns the clock on the twin; processes that must see exact instants hold it.
TWIN_CLOCK = "ECS_TWIN_CLOCK"
TWIN_HOLD = "ECS_TWIN_HOLD"

# Contact features.
CONTACT_PREDICTED = "ECS_CONTACT_PREDICTED"  # ecs-runtime's model rollout
CONTACT_MEASURED = "ECS_CONTACT_MEASURED"  # scanner + labeler

# Planner and supervision.
PLANNER_STATUS = "ECS_PLANNER_STATUS"
HEARTBEAT = "ECS_HEARTBEAT"
FAULT = "ECS_FAULT"

MESSAGE_TYPES = MappingProxyType({
    ROBOT_STATE: ecs_lcm.robot_state_t,
    EE_TARGET: ecs_lcm.ee_target_t,
    BRIDGE_REQUEST: ecs_lcm.bridge_request_t,
    WRENCH_RAW: ecs_lcm.wrench_t,
    WRENCH_FILTERED: ecs_lcm.wrench_t,
    CAMERA_CLOUD: ecs_lcm.point_cloud_t,
    SCANNER_CLOUD: ecs_lcm.point_cloud_t,
    SCANNER_REQUEST: ecs_lcm.scan_request_t,
    TWIN_ARM_SETPOINT: ecs_lcm.arm_setpoint_t,
    TWIN_ARM_STATE: ecs_lcm.arm_state_t,
    TWIN_CONTACT_TRUTH: ecs_lcm.contact_state_t,
    TWIN_SCENE: ecs_lcm.twin_scene_t,
    TWIN_CLOCK: ecs_lcm.twin_clock_t,
    TWIN_HOLD: ecs_lcm.twin_hold_t,
    CONTACT_PREDICTED: ecs_lcm.contact_state_t,
    CONTACT_MEASURED: ecs_lcm.contact_state_t,
    PLANNER_STATUS: ecs_lcm.planner_status_t,
    HEARTBEAT: ecs_lcm.heartbeat_t,
    FAULT: ecs_lcm.fault_t,
})

# The channels firmware_bridge uses; its C++ defaults must carry exactly these names.
BRIDGE_CHANNELS = (ROBOT_STATE, EE_TARGET, BRIDGE_REQUEST, WRENCH_RAW, HEARTBEAT, FAULT, TWIN_ARM_SETPOINT,
                   TWIN_ARM_STATE)


def decode(channel: str, data: bytes):
    """Decodes a message on a known channel; raises ValueError naming the channel for anything else."""
    try:
        msg_type = MESSAGE_TYPES[channel]
    except KeyError:
        raise ValueError(f"unknown LCM channel {channel!r}") from None
    try:
        return msg_type.decode(data)
    except ValueError as exc:
        raise ValueError(f"malformed {msg_type.__name__} on {channel}: {exc}") from None
