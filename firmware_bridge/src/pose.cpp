#include "ecs_bridge/pose.hpp"

#include <algorithm>
#include <cmath>

namespace ecs_bridge {

double RotationAngle(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b) {
  const double dot = std::abs(a.normalized().dot(b.normalized()));
  return 2.0 * std::acos(std::min(1.0, dot));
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
