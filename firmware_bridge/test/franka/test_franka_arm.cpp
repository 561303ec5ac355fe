// The libfranka backend, built against libfranka 0.9.2, against a fake FCI peer on 127.0.0.1 (fake_fci.hpp):
// construction, the torque loop under libfranka's rate limiter, a reflex and its recovery, a lost connection, and
// no robot at all.
#include <gtest/gtest.h>

#include <chrono>
#include <functional>
#include <future>
#include <mutex>
#include <string>

#include <franka/exception.h>

#include "ecs_bridge/franka_arm.hpp"
#include "ecs_lcm/robot_state_t.hpp"
#include "fake_fci.hpp"

namespace ecs_bridge {
namespace {

using testing::FakeFci;

const Eigen::Vector3d kStart(0.4, 0.0, 0.3);

FrankaOptions Options() {
  FrankaOptions o;
  o.robot_ip = "127.0.0.1";
  // The toy arm's own impedance (the cell's is cell.arm, read from config): only the law is under test here.
  o.translational_stiffness_n_per_m = 500.0;
  o.rotational_stiffness_nm_per_rad = 25.0;
  o.collision_torque_threshold_nm = 20.0;
  o.collision_force_threshold_n = 25.0;
  o.enforce_realtime = false;  // the fake runs on no real-time kernel
  return o;
}

// FrankaArm::Run on a thread of its own, as main's RunFranka runs it; `tick` is called on libfranka's thread once per
// state (as Bridge::Tick is) and returns false to stop. The wall-time bound only ends a hang.
void RunUntil(FrankaArm& arm, const std::function<bool()>& tick) {
  auto run = std::async(std::launch::async, [&] { arm.Run(tick); });
  ASSERT_EQ(run.wait_for(std::chrono::seconds(60)), std::future_status::ready) << "Run did not return";
  run.get();
}

TEST(FrankaArm, NoRobotIsAClearError) {
  try {
    FrankaArm arm(Options());
    FAIL() << "connected to nothing";
  } catch (const franka::NetworkException& e) {
    EXPECT_NE(std::string(e.what()).find("libfranka"), std::string::npos) << e.what();
  }
}

TEST(FrankaArm, ConnectsLoadsTheModelSetsTheReflexesAndReadsThePose) {
  FakeFci fci(ECS_FAKE_FCIMODELS, kStart);
  FrankaArm arm(Options());
  EXPECT_TRUE(arm.state().valid);
  EXPECT_LT((arm.state().pose.position_m - kStart).norm(), 1e-12);
  EXPECT_EQ(arm.state().robot_mode, ecs_lcm::robot_state_t::MODE_IDLE);
  const auto counts = fci.counts();
  EXPECT_EQ(counts.connects, 1);
  EXPECT_EQ(counts.collision_behaviors, 1);
  EXPECT_EQ(counts.collision_torque_thresholds[6], 20.0);
}

TEST(FrankaArm, TheTorqueLoopTakesTheArmToTheSetpointUnderTheRateLimiter) {
  FakeFci fci(ECS_FAKE_FCIMODELS, kStart);
  FrankaArm arm(Options());
  Pose target = arm.state().pose;
  target.position_m += Eigen::Vector3d(0.03, -0.02, 0.01);
  target.orientation = Eigen::Quaterniond(Eigen::AngleAxisd(0.05, Eigen::Vector3d::UnitZ()));
  arm.SendSetpoint(target, 0);
  int ticks = 0;
  bool arrived = false;
  int8_t mode = -1;
  RunUntil(arm, [&] {
    const ArmState& s = arm.state();
    mode = s.robot_mode;
    arrived = (s.pose.position_m - target.position_m).norm() < 1e-3 &&
              s.pose.orientation.angularDistance(target.orientation) < 1e-3 && s.twist.norm() < 1e-3;
    return !arrived && ++ticks < 20000;
  });
  EXPECT_TRUE(arrived) << "after " << ticks << " ticks at " << arm.state().pose.position_m.transpose() << ", speed "
                       << arm.state().twist.norm();
  EXPECT_EQ(mode, ecs_lcm::robot_state_t::MODE_MOVE);
  EXPECT_LT((fci.position() - target.position_m).norm(), 2e-3);
  const auto counts = fci.counts();
  EXPECT_EQ(counts.moves, 1);
  EXPECT_EQ(counts.finished_motions, 1);
  // 15 N was asked at once; libfranka's limiter spreads it at 1000 N*m/s (1 per 1 ms command).
  EXPECT_LE(counts.max_torque_step_nm, 1.0);
  EXPECT_GT(counts.max_torque_step_nm, 0.9);
}

TEST(FrankaArm, AReflexIsReportedAndHeldUntilARecoveryIsAskedFor) {
  FakeFci fci(ECS_FAKE_FCIMODELS, kStart);
  FrankaArm arm(Options());
  int ticks = 0, ticks_in_error = 0, ticks_after = 0;
  std::string error;
  bool asked = false;
  RunUntil(arm, [&] {
    const ArmState& s = arm.state();
    if (++ticks == 200) fci.TriggerReflex();
    if (!s.error.empty()) {
      error = s.error;
      // Held: ticks go on while the arm is in error, and nothing recovers until asked.
      if (++ticks_in_error == 300) {
        EXPECT_EQ(fci.counts().recoveries, 0);
        arm.Recover();
        asked = true;
      }
    } else if (asked && ++ticks_after == 300) {
      return false;
    }
    return ticks < 20000;
  });
  EXPECT_NE(error.find("reflex"), std::string::npos) << error;
  EXPECT_GE(ticks_in_error, 300);
  EXPECT_EQ(ticks_after, 300) << "no new motion after the recovery";
  const auto counts = fci.counts();
  EXPECT_EQ(counts.reflexes, 1);
  EXPECT_EQ(counts.recoveries, 1);
  EXPECT_EQ(counts.moves, 2);  // the motion the reflex ended, and the one after recovery
}

TEST(FrankaArm, ALostConnectionEndsTheLoopWithANetworkError) {
  FakeFci fci(ECS_FAKE_FCIMODELS, kStart);
  FrankaArm arm(Options());
  int ticks = 0;
  auto run = std::async(std::launch::async, [&] {
    arm.Run([&] {
      if (++ticks == 100) fci.Drop();
      return true;
    });
  });
  ASSERT_EQ(run.wait_for(std::chrono::seconds(60)), std::future_status::ready) << "Run did not return";
  EXPECT_THROW(run.get(), franka::NetworkException);
}

}  // namespace
}  // namespace ecs_bridge
