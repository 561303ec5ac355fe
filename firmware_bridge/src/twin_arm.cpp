#include <cmath>

#include "ecs_bridge/arm.hpp"
#include "ecs_bridge/decode.hpp"

namespace ecs_bridge {

TwinArm::TwinArm(lcm::LCM& bus, const std::string& state_channel, const std::string& setpoint_channel,
                 const std::string& heartbeat_channel)
    : bus_(bus), setpoint_channel_(setpoint_channel) {
  bus_.subscribe(state_channel, &TwinArm::OnState, this);
  bus_.subscribe(heartbeat_channel, &TwinArm::OnHeartbeat, this);
}

void TwinArm::OnHeartbeat(const lcm::ReceiveBuffer* rbuf, const std::string&) {
  ecs_lcm::heartbeat_t msg{};
  if (!Decode(rbuf, msg) || msg.process != "ecs-sim") return;
  // Only this twin's: stamped within a second of its current time (a replayed log's heartbeats are not).
  if (tick_ < 0 || msg.utime < utime_ - 1000000 || msg.utime > utime_ + 1000000) return;
  twin_pid_ = msg.pid;
}

void TwinArm::OnState(const lcm::ReceiveBuffer* rbuf, const std::string&) {
  ++received_;
  ecs_lcm::arm_state_t msg{};
  if (!Decode(rbuf, msg)) {
    ++malformed_;
    return;
  }
  Pose pose;
  pose.position_m = Eigen::Vector3d(msg.ee_position_m[0], msg.ee_position_m[1], msg.ee_position_m[2]);
  pose.orientation = QuaternionFromWxyz(msg.ee_quaternion_wxyz);
  if (!pose.IsFinite() || std::abs(pose.orientation.norm() - 1.0) > 1e-3 || !std::isfinite(msg.sim_time_s) ||
      msg.tick < 0) {
    ++malformed_;
    return;
  }
  // A state of another twin (another epoch: a log replayed onto the bus), or of this one's past, is not the arm.
  // Only once the link is lost may a new twin (ecs-sim restarted) take over.
  const int64_t epoch_utime = msg.utime - msg.tick * kTickUs;
  if (tick_ >= 0 && !accept_new_twin_ && (epoch_utime != epoch_utime_ || msg.tick < tick_)) {
    ++malformed_;
    return;
  }
  accept_new_twin_ = false;
  epoch_utime_ = epoch_utime;
  heard_ = true;
  if (msg.tick == tick_) {
    // The twin is paused on this tick and repeats its state: answer again, in case the answer was lost.
    if (have_answer_) bus_.publish(setpoint_channel_, &last_answer_);
    if (on_repeat_) on_repeat_();
    return;
  }
  tick_ = msg.tick;
  sim_time_s_ = msg.sim_time_s;
  utime_ = msg.utime;
  state_.valid = true;
  state_.pose = pose;
  for (int i = 0; i < 6; ++i) state_.twist[i] = msg.ee_twist[i];
  state_.robot_mode = msg.robot_mode;
  state_.receipt_steady_s = msg.sim_time_s;
  if (on_tick_) on_tick_();
}

void TwinArm::SendSetpoint(const Pose& setpoint, int64_t utime) {
  ecs_lcm::arm_setpoint_t msg{};
  msg.utime = utime;
  msg.tick = tick_;
  msg.seq = ++seq_;
  for (int i = 0; i < 3; ++i) msg.position_m[i] = setpoint.position_m[i];
  QuaternionToWxyz(setpoint.orientation, msg.quaternion_wxyz);
  bus_.publish(setpoint_channel_, &msg);
  last_answer_ = msg;
  have_answer_ = true;
}

}  // namespace ecs_bridge
