// The Panda via libfranka 0.9 (the last release for the Panda). Built with -DECS_WITH_LIBFRANKA=ON (make setup
// builds the vendored libfranka, or finds the system's). Deliberately thin: libfranka's 1 kHz torque callback runs
// the same Bridge::Tick the twin backend runs, then renders a Cartesian impedance toward the bridge's setpoint.
// A reflex ends libfranka's control loop with a ControlException; the arm then reports it (ArmState::error) and
// keeps ticking on read-only states until Recover() (an operator's REQUEST_RECOVER) runs automaticErrorRecovery.
#pragma once

#include <array>
#include <functional>
#include <memory>
#include <string>

#include <franka/model.h>
#include <franka/robot.h>

#include "ecs_bridge/arm.hpp"

namespace ecs_bridge {

struct FrankaOptions {
  std::string robot_ip;
  double translational_stiffness_n_per_m;
  double rotational_stiffness_nm_per_rad;
  double collision_torque_threshold_nm;  // every joint, lower = upper (the reflex threshold)
  double collision_force_threshold_n;  // every Cartesian axis
  bool enforce_realtime;  // RealtimeConfig::kEnforce (the real cell) or kIgnore (the mock, a non-RT machine)
};

class FrankaArm final : public ArmBackend {
 public:
  // Connects, loads the model and sets the collision behaviour. Throws franka::Exception.
  explicit FrankaArm(const FrankaOptions& options);
  const char* name() const override { return "franka"; }
  const ArmState& state() const override { return state_; }
  void SendSetpoint(const Pose& setpoint, int64_t wall_utime) override;
  void Recover() override;
  int64_t rejected_states() const override { return 0; }

  // Runs libfranka's control loop; `tick` is called once per 1 kHz cycle (handle LCM, Bridge::Tick) and returns
  // false to stop. A reflex does not end it (see above); a lost connection does: throws franka::NetworkException.
  void Run(const std::function<bool()>& tick);

 private:
  void Update(const franka::RobotState& s);
  franka::Torques Torques(const franka::RobotState& s) const;
  // Ticks on states read without control until `tick` says stop or a recovery is asked for; false on stop.
  bool WaitForRecovery(const std::function<bool()>& tick);

  FrankaOptions options_;
  std::unique_ptr<franka::Robot> robot_;
  std::unique_ptr<franka::Model> model_;
  ArmState state_;
  Pose setpoint_;
  bool recover_requested_ = false;
};

}  // namespace ecs_bridge
