#include "ecs_bridge/franka_arm.hpp"

#include <chrono>
#include <cmath>

#include <Eigen/Dense>
#include <franka/control_types.h>
#include <franka/exception.h>
#include <franka/lowpass_filter.h>

namespace ecs_bridge {
namespace {

double SteadyNowS() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

}  // namespace

FrankaArm::FrankaArm(const FrankaOptions& options) : options_(options) {
  robot_ = std::make_unique<franka::Robot>(
      options_.robot_ip, options_.enforce_realtime ? franka::RealtimeConfig::kEnforce : franka::RealtimeConfig::kIgnore);
  model_ = std::make_unique<franka::Model>(robot_->loadModel());
  const double t = options_.collision_torque_threshold_nm, f = options_.collision_force_threshold_n;
  robot_->setCollisionBehavior({{t, t, t, t, t, t, t}}, {{t, t, t, t, t, t, t}}, {{f, f, f, f, f, f}},
                               {{f, f, f, f, f, f}});
  Update(robot_->readOnce());
  setpoint_ = state_.pose;
}

void FrankaArm::Update(const franka::RobotState& s) {
  const Eigen::Affine3d T(Eigen::Matrix4d::Map(s.O_T_EE.data()));
  state_.valid = true;
  state_.pose.position_m = T.translation();
  state_.pose.orientation = Eigen::Quaterniond(T.linear()).normalized();
  const std::array<double, 42> jac = model_->zeroJacobian(franka::Frame::kEndEffector, s);
  state_.twist = Eigen::Map<const Eigen::Matrix<double, 6, 7>>(jac.data()) *
                 Eigen::Map<const Eigen::Matrix<double, 7, 1>>(s.dq.data());
  state_.robot_mode = static_cast<int8_t>(s.robot_mode);  // franka::RobotMode has robot_state_t's MODE_* order
  state_.command_success_rate = static_cast<float>(s.control_command_success_rate);
  state_.receipt_steady_s = SteadyNowS();
}

void FrankaArm::SendSetpoint(const Pose& setpoint, int64_t) { setpoint_ = setpoint; }

void FrankaArm::Recover() {
  if (!state_.error.empty()) recover_requested_ = true;
}

franka::Torques FrankaArm::Torques(const franka::RobotState& s) const {
  const std::array<double, 7> coriolis = model_->coriolis(s);
  const std::array<double, 42> jac = model_->zeroJacobian(franka::Frame::kEndEffector, s);
  const Eigen::Map<const Eigen::Matrix<double, 6, 7>> J(jac.data());
  const Eigen::Map<const Eigen::Matrix<double, 7, 1>> dq(s.dq.data());
  Eigen::Matrix<double, 6, 1> error;
  error.head<3>() = state_.pose.position_m - setpoint_.position_m;
  Eigen::Quaterniond q = state_.pose.orientation;
  if (setpoint_.orientation.coeffs().dot(q.coeffs()) < 0) q.coeffs() *= -1.0;
  const Eigen::AngleAxisd aa(q * setpoint_.orientation.inverse());
  error.tail<3>() = aa.axis() * aa.angle();
  const double kp = options_.translational_stiffness_n_per_m, kr = options_.rotational_stiffness_nm_per_rad;
  Eigen::Matrix<double, 6, 1> stiffness, damping;
  stiffness << kp, kp, kp, kr, kr, kr;
  damping << 2 * std::sqrt(kp), 2 * std::sqrt(kp), 2 * std::sqrt(kp), 2 * std::sqrt(kr), 2 * std::sqrt(kr),
      2 * std::sqrt(kr);
  const Eigen::Matrix<double, 7, 1> tau =
      J.transpose() * (-(stiffness.asDiagonal() * error) - damping.asDiagonal() * (J * dq)) +
      Eigen::Map<const Eigen::Matrix<double, 7, 1>>(coriolis.data());
  franka::Torques out{{0, 0, 0, 0, 0, 0, 0}};
  Eigen::Map<Eigen::Matrix<double, 7, 1>>(out.tau_J.data()) = tau;
  return out;
}

bool FrankaArm::WaitForRecovery(const std::function<bool()>& tick) {
  bool stop = false;
  robot_->read([&](const franka::RobotState& s) {
    Update(s);
    stop = !tick();
    return !stop && !recover_requested_;
  });
  return !stop;
}

void FrankaArm::Run(const std::function<bool()>& tick) {
  while (true) {
    if (!state_.error.empty()) {
      if (!WaitForRecovery(tick)) return;
      try {
        robot_->automaticErrorRecovery();  // only ever on an explicit REQUEST_RECOVER
        state_.error.clear();
      } catch (const franka::CommandException& e) {
        state_.error = std::string(e.what()) + " (recovery failed)";  // still latched; the next request may do it
      }
      recover_requested_ = false;
      setpoint_ = state_.pose;  // the arm may have moved: hold where it is
      continue;
    }
    bool stop = false;
    try {
      // Rate limiting and the low-pass filter given explicitly: 0.9.x defaults them on, 0.10+ turns limit_rate off.
      robot_->control(
          [&](const franka::RobotState& s, franka::Duration) -> franka::Torques {
            Update(s);
            stop = !tick();
            franka::Torques tau = Torques(s);
            if (stop) return franka::MotionFinished(tau);
            return tau;
          },
          true, franka::kDefaultCutoffFrequency);
    } catch (const franka::ControlException& e) {
      // A reflex (or a discontinuity the robot refused): the arm has stopped itself. Latched until recovered.
      state_.error = e.what();
      Update(robot_->readOnce());
      continue;
    }
    if (stop) return;
  }
}

}  // namespace ecs_bridge
