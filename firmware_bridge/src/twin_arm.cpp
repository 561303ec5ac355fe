#include <cmath>

#include "ecs_bridge/arm.hpp"
#include "ecs_lcm/arm_setpoint_t.hpp"

namespace ecs_bridge {

TwinArm::TwinArm(lcm::LCM& bus, const std::string& state_channel, const std::string& setpoint_channel,
                 double (*steady_now_s)())
    : bus_(bus), setpoint_channel_(setpoint_channel), steady_now_s_(steady_now_s) {
  bus_.subscribe(state_channel, &TwinArm::OnState, this);
}

void TwinArm::OnState(const lcm::ReceiveBuffer* rbuf, const std::string&) {
  ++received_;
  ecs_lcm::arm_state_t decoded{};
  if (decoded.decode(rbuf->data, 0, static_cast<int>(rbuf->data_size)) < 0) {
    ++malformed_;
    return;
  }
  const ecs_lcm::arm_state_t* msg = &decoded;
  Pose pose;
  pose.position_m = Eigen::Vector3d(msg->ee_position_m[0], msg->ee_position_m[1], msg->ee_position_m[2]);
  pose.orientation = QuaternionFromWxyz(msg->ee_quaternion_wxyz);
  if (!pose.IsFinite() || std::abs(pose.orientation.norm() - 1.0) > 1e-3) {
    ++malformed_;
    return;
  }
  state_.valid = true;
  state_.pose = pose;
  for (int i = 0; i < 6; ++i) state_.twist[i] = msg->ee_twist[i];
  state_.robot_mode = msg->robot_mode;
  state_.receipt_steady_s = steady_now_s_();
}

void TwinArm::SendSetpoint(const Pose& setpoint, int64_t wall_utime) {
  ecs_lcm::arm_setpoint_t msg{};
  msg.utime = wall_utime;
  msg.seq = ++seq_;
  for (int i = 0; i < 3; ++i) msg.position_m[i] = setpoint.position_m[i];
  QuaternionToWxyz(setpoint.orientation, msg.quaternion_wxyz);
  bus_.publish(setpoint_channel_, &msg);
}

}  // namespace ecs_bridge
