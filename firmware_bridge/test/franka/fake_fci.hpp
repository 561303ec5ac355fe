// A fake Franka Control Interface peer for the libfranka backend's tests: the robot side of libfranka 0.9.2's
// protocol v5 (research_interface, the headers libfranka's own MockServer uses) on 127.0.0.1:1337, TCP commands and
// 1 kHz UDP states from its own thread, as the robot streams them (libfranka's MockServer sends states only in
// lock-step with queued commands and cannot read a TCP request while it streams, which a control loop needs).
//
// The arm is a toy (fake_fcimodels.cpp): joints 0-2 are the end effector's x, y, z offset from `start`, joints 3-5
// its rotation vector, unit inertia; the commanded torques of a running motion drive it, a stopped one is held.
// A test can trigger a reflex (the running motion aborts as the Panda's does: robot mode kReflex, the Move answered
// kReflexAborted), and drop the connection.
#pragma once

#include <array>
#include <atomic>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <Eigen/Core>
#include <Poco/Net/ServerSocket.h>

namespace ecs_bridge::testing {

class FakeFci {
 public:
  struct Counts {
    int connects = 0;
    int collision_behaviors = 0;
    int moves = 0;
    int recoveries = 0;
    int finished_motions = 0;
    int reflexes = 0;
    double max_torque_step_nm = 0;  // between consecutive commands of one motion (the rate limiter's doing)
    std::array<double, 7> collision_torque_thresholds{};  // the lower torque thresholds last set
  };

  // model_library: the shared library loadModel() receives.
  FakeFci(const std::string& model_library, const Eigen::Vector3d& start);
  ~FakeFci();
  FakeFci(const FakeFci&) = delete;
  FakeFci& operator=(const FakeFci&) = delete;

  void TriggerReflex() { reflex_requested_ = true; }
  // Closes the client's connection and stops streaming to it, as a cable pulled out.
  void Drop() { drop_requested_ = true; }
  Eigen::Vector3d position() const;
  Counts counts() const;

 private:
  void Serve();
  void ServeClient(class ClientLink& link);

  Poco::Net::ServerSocket server_;
  std::vector<char> model_library_;
  Eigen::Vector3d start_;
  std::atomic<bool> stop_{false};
  std::atomic<bool> reflex_requested_{false};
  std::atomic<bool> drop_requested_{false};
  mutable std::mutex mutex_;
  Eigen::Matrix<double, 7, 1> q_ = Eigen::Matrix<double, 7, 1>::Zero();
  Counts counts_;
  std::thread thread_;
};

}  // namespace ecs_bridge::testing
