// Poses and wrenches of the bridge, and conversions to and from the LCM arrays.
#pragma once

#include <Eigen/Geometry>

namespace ecs_bridge {

// T_base_ee: the EE pose in the robot base frame.
struct Pose {
  Eigen::Vector3d position_m = Eigen::Vector3d::Zero();
  Eigen::Quaterniond orientation = Eigen::Quaterniond::Identity();  // EE -> base

  bool IsFinite() const { return position_m.allFinite() && orientation.coeffs().allFinite(); }
};

struct Wrench {
  Eigen::Vector3d force_n = Eigen::Vector3d::Zero();
  Eigen::Vector3d torque_nm = Eigen::Vector3d::Zero();
};

// Angle in rad of the rotation taking a to b.
double RotationAngle(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b);

// LCM stores quaternions as (w, x, y, z); Eigen's constructor takes them in that order too.
inline Eigen::Quaterniond QuaternionFromWxyz(const double wxyz[4]) {
  return Eigen::Quaterniond(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
}

// Writes (w, x, y, z) with w >= 0.
void QuaternionToWxyz(const Eigen::Quaterniond& q, double wxyz[4]);

}  // namespace ecs_bridge
