#include "ecs_bridge/interpolator.hpp"

#include <algorithm>

namespace ecs_bridge {

void TargetInterpolator::Reset(const Pose& pose) {
  setpoint_ = pose;
  target_ = pose;
}

void TargetInterpolator::SetTarget(const Pose& target) {
  target_ = target;
  target_.orientation.normalize();
}

bool TargetInterpolator::AtTarget() const {
  return (setpoint_.position_m - target_.position_m).norm() < 1e-9 &&
         RotationAngle(setpoint_.orientation, target_.orientation) < 1e-9;
}

const Pose& TargetInterpolator::Step(double dt_s) {
  const Eigen::Vector3d dp = target_.position_m - setpoint_.position_m;
  const double distance = dp.norm();
  const double max_step = limits_.max_speed_m_per_s * dt_s;
  setpoint_.position_m = distance <= max_step ? target_.position_m : setpoint_.position_m + dp * (max_step / distance);

  const double angle = RotationAngle(setpoint_.orientation, target_.orientation);
  const double max_turn = limits_.max_angular_speed_rad_per_s * dt_s;
  if (angle <= max_turn) {
    setpoint_.orientation = target_.orientation;  // exactly: AtTarget compares against it
  } else {
    setpoint_.orientation = setpoint_.orientation.slerp(max_turn / angle, target_.orientation).normalized();
  }
  return setpoint_;
}

}  // namespace ecs_bridge
