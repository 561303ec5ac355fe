// Moves the setpoint toward the target at bounded speed, so a new target never makes the setpoint jump
// (discontinuous setpoints trip the Panda's reflexes). Pure: the caller passes dt.
#pragma once

#include "ecs_bridge/pose.hpp"

namespace ecs_bridge {

struct MotionLimits {  // bridge.motion of the config
  double max_speed_m_per_s;
  double max_angular_speed_rad_per_s;
};

class TargetInterpolator {
 public:
  explicit TargetInterpolator(const MotionLimits& limits) : limits_(limits) {}

  // Jumps setpoint and target to `pose` (start-up, or after the arm moved on its own).
  void Reset(const Pose& pose);
  void SetTarget(const Pose& target);
  // Advances the setpoint by at most speed * dt toward the target and returns it.
  const Pose& Step(double dt_s);

  const Pose& setpoint() const { return setpoint_; }
  const Pose& target() const { return target_; }
  bool AtTarget() const;

 private:
  MotionLimits limits_;
  Pose setpoint_;
  Pose target_;
};

}  // namespace ecs_bridge
