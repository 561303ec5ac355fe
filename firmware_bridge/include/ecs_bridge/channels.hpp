// Default LCM channel names of firmware_bridge. These mirror ecs_runtime/channels.py, the one place channel names
// are defined; tests/test_channels.py fails if the two disagree.
#pragma once

namespace ecs_bridge::channels {

inline constexpr const char* kRobotState = "ECS_ROBOT_STATE";
inline constexpr const char* kEeTarget = "ECS_EE_TARGET";
inline constexpr const char* kBridgeRequest = "ECS_BRIDGE_REQUEST";
inline constexpr const char* kWrenchRaw = "ECS_WRENCH_RAW";
inline constexpr const char* kHeartbeat = "ECS_HEARTBEAT";
inline constexpr const char* kFault = "ECS_FAULT";
// The twin backend's arm link (ecs-sim), in place of libfranka.
inline constexpr const char* kTwinArmSetpoint = "ECS_TWIN_ARM_SETPOINT";
inline constexpr const char* kTwinArmState = "ECS_TWIN_ARM_STATE";

}  // namespace ecs_bridge::channels
