"""Every LCM channel name in ecs, and the message type each carries.

This is the one place channel names are defined. firmware_bridge/include/ecs_bridge/channels.hpp mirrors the
bridge's subset as its defaults; tests/test_channels.py checks the two agree.
"""
from __future__ import annotations

import time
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
CAMERA_REQUEST = "ECS_CAMERA_REQUEST"  # a frame now, besides the periodic stream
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
    CAMERA_REQUEST: ecs_lcm.camera_request_t,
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
    return decode_as(msg_type, data, channel)


def decode_as(msg_type, data: bytes, channel: str = "?"):
    """msg_type.decode(data), or ValueError naming the type and channel: lcm-gen's decoders raise struct.error on a
    truncated datagram, UnicodeDecodeError on a bad string, MemoryError on a huge length; none may end a process. A
    point cloud must also hold exactly its points (12 bytes each), so no reader has to check again."""
    try:
        msg = msg_type.decode(data)
    except Exception as exc:  # noqa: BLE001 - every decoder failure is one kind of bad input here
        raise ValueError(f"malformed {msg_type.__name__} on {channel}: {type(exc).__name__}: {exc}") from None
    if msg_type is ecs_lcm.point_cloud_t and not (msg.num_points >= 0 and len(msg.data) == msg.num_bytes ==
                                                   12 * msg.num_points):
        raise ValueError(f"malformed point_cloud_t on {channel}: {msg.num_points} points in {len(msg.data)} bytes "
                         f"(num_bytes {msg.num_bytes}; 12 per point)")
    return msg


class MalformedReport:
    """Counts dropped messages per channel; the first on a channel and then at most one per period_s are reported
    (to publish_fault if given, which then logs too, else as a log line), so a flood cannot flood the log."""

    def __init__(self, log, publish_fault=None, period_s: float = 1.0, wall=None):
        self.log, self.publish_fault, self.period_s = log, publish_fault, period_s
        self.wall = wall or time.monotonic
        self.counts: dict[str, int] = {}
        self._reported: dict[str, tuple[float, int]] = {}

    def __call__(self, channel: str, error: Exception) -> None:
        count = self.counts[channel] = self.counts.get(channel, 0) + 1
        now = self.wall()
        last = self._reported.get(channel)
        if last is not None and now - last[0] < self.period_s:
            return
        since = count - (last[1] if last else 0)
        self._reported[channel] = (now, count)
        message = f"dropped {since} message(s) on {channel} ({count} in all): {error}"
        if self.publish_fault is not None:
            self.publish_fault(message)
        else:
            self.log.warning("%s", message)

    @property
    def total(self) -> int:
        return sum(self.counts.values())
