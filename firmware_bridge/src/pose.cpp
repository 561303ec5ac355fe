#include "ecs_bridge/pose.hpp"

#include <cmath>

namespace ecs_bridge {

double RotationAngle(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b) {
  // atan2 of the relative rotation, not acos of the dot product: acos turns a rounding error of 1e-16 in the dot
  // into an angle of 3e-8 rad, so two equal orientations could never compare equal to within 1e-9.
  const Eigen::Quaterniond relative = a.normalized().conjugate() * b.normalized();
  return 2.0 * std::atan2(relative.vec().norm(), std::abs(relative.w()));
}

void QuaternionToWxyz(const Eigen::Quaterniond& q_in, double wxyz[4]) {
  Eigen::Quaterniond q = q_in.normalized();
  if (q.w() < 0) q.coeffs() *= -1.0;
  wxyz[0] = q.w();
  wxyz[1] = q.x();
  wxyz[2] = q.y();
  wxyz[3] = q.z();
}

}  // namespace ecs_bridge
