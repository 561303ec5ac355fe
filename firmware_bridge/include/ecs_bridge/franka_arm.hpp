// The Panda via libfranka. Built only with -DECS_WITH_LIBFRANKA=ON where libfranka is installed; it has never
// been compiled or run here (no libfranka, no arm). Deliberately thin: libfranka's 1 kHz torque callback runs
// the same Bridge::Tick the twin backend runs, then renders a Cartesian impedance toward the bridge's setpoint.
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
  // false to stop. Throws franka::Exception on a reflex or a communication error.
  void Run(const std::function<bool()>& tick);

 private:
  void Update(const franka::RobotState& s, double steady_now_s);
  franka::Torques Torques(const franka::RobotState& s) const;

  FrankaOptions options_;
  std::unique_ptr<franka::Robot> robot_;
  std::unique_ptr<franka::Model> model_;
  ArmState state_;
  Pose setpoint_;
  bool recover_requested_ = false;
};

}  // namespace ecs_bridge
