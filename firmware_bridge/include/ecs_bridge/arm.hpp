// The arm behind the bridge. Backends: the twin (LCM arm link to ecs-sim) and the Panda (libfranka, optional).
// Everything backend-independent (guard, interpolation, state conversion) lives in Bridge, which the twin
// backend exercises in every test.
#pragma once

#include <functional>
#include <string>
#include <utility>

#include <Eigen/Core>
#include <lcm/lcm-cpp.hpp>

#include "ecs_bridge/pose.hpp"
#include "ecs_lcm/arm_setpoint_t.hpp"
#include "ecs_lcm/arm_state_t.hpp"
#include "ecs_lcm/heartbeat_t.hpp"

namespace ecs_bridge {

struct ArmState {
  bool valid = false;              // at least one state has arrived
  Pose pose;                       // measured EE pose, base frame
  Eigen::Matrix<double, 6, 1> twist = Eigen::Matrix<double, 6, 1>::Zero();  // m/s, rad/s, base frame
  int8_t robot_mode = 0;           // ecs_lcm::robot_state_t::MODE_*
  float command_success_rate = 1.0f;
  double receipt_steady_s = 0.0;
  // Non-empty while the arm is stopped by an error of its own (a libfranka reflex: why), until Recover() clears it.
  std::string error;
};

class ArmBackend {
 public:
  virtual ~ArmBackend() = default;
  virtual const char* name() const = 0;
  virtual const ArmState& state() const = 0;
  // Sends the setpoint the arm's impedance controller tracks until the next call.
  virtual void SendSetpoint(const Pose& setpoint, int64_t utime) = 0;
  // Explicit error recovery (libfranka automaticErrorRecovery); only ever called on an operator's request.
  virtual void Recover() = 0;
  // States that arrived but could not be used (malformed, non-finite, another twin's); reported in the heartbeat.
  virtual int64_t rejected_states() const = 0;
};

// The twin's arm: ecs-sim publishes arm_state_t, the bridge answers each tick with one arm_setpoint_t (lockstep, as
// libfranka's FCI drives the control callback by the robot's state packets). The LCM instance is the bridge's own;
// its handle loop delivers the states, and on_tick runs the bridge's control step for each new tick, in arrival order.
// Time on the twin is the twin's: the state's simulated time and twin utime.
class TwinArm final : public ArmBackend {
 public:
  TwinArm(lcm::LCM& bus, const std::string& state_channel, const std::string& setpoint_channel,
          const std::string& heartbeat_channel);
  const char* name() const override { return "twin"; }
  const ArmState& state() const override { return state_; }
  void SendSetpoint(const Pose& setpoint, int64_t utime) override;
  void Recover() override {}
  int64_t rejected_states() const override { return malformed_; }
  int64_t received_states() const { return received_; }

  // Called once per new tick, after the state is stored; it must end in one SendSetpoint (the answer).
  void set_on_tick(std::function<void()> on_tick) { on_tick_ = std::move(on_tick); }
  // For each repeat of a tick the twin is paused on (after the answer is repeated): the bridge repeats its state, so
  // a job that holds the twin in place while it waits for the bridge's first state hears it.
  void set_on_repeat(std::function<void()> on_repeat) { on_repeat_ = std::move(on_repeat); }
  // Any state, new or repeated, since the last call: the twin is alive (paused or not).
  bool TakeHeard() { return std::exchange(heard_, false); }
  // After a lost link: the next state may come from a new twin (another epoch, ticks from 0).
  void AcceptNewTwin() { accept_new_twin_ = true; }
  int64_t tick() const { return tick_; }
  double sim_time_s() const { return sim_time_s_; }
  int64_t utime() const { return utime_; }
  // ecs-sim's pid, from its heartbeat in this twin's time (-1 until heard): whether a silent twin is gone or busy.
  int64_t twin_pid() const { return twin_pid_; }

 private:
  void OnState(const lcm::ReceiveBuffer* rbuf, const std::string& channel);
  void OnHeartbeat(const lcm::ReceiveBuffer* rbuf, const std::string& channel);

  lcm::LCM& bus_;
  std::string setpoint_channel_;
  std::function<void()> on_tick_;
  std::function<void()> on_repeat_;
  ArmState state_;
  int64_t seq_ = 0;
  int64_t malformed_ = 0;
  int64_t received_ = 0;
  int64_t tick_ = -1;
  double sim_time_s_ = 0.0;
  int64_t utime_ = 0;
  bool heard_ = false;
  bool accept_new_twin_ = false;
  int64_t epoch_utime_ = 0;  // twin time at tick 0: utime = epoch + tick * 1 ms
  int64_t twin_pid_ = -1;
  static constexpr int64_t kTickUs = 1000;
  bool have_answer_ = false;
  ecs_lcm::arm_setpoint_t last_answer_{};
};

}  // namespace ecs_bridge
