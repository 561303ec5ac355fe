#include <gtest/gtest.h>

#include <cstdlib>

#include "ecs_bridge/interpolator.hpp"

namespace ecs_bridge {
namespace {

TEST(Interpolator, RateLimitsTranslationAndRotation) {
  MotionLimits limits{0.1, 0.5};
  TargetInterpolator interp(limits);
  Pose start;
  start.position_m = {0.5, 0, 0.2};
  interp.Reset(start);
  Pose target = start;
  target.position_m += Eigen::Vector3d(0.01, 0, 0);
  target.orientation = Eigen::Quaterniond(Eigen::AngleAxisd(0.05, Eigen::Vector3d::UnitX()));
  interp.SetTarget(target);
  Pose previous = interp.setpoint();
  int ticks = 0;
  while (!interp.AtTarget() && ticks < 1000) {
    const Pose& now = interp.Step(0.001);
    EXPECT_LE((now.position_m - previous.position_m).norm(), 0.1 * 0.001 + 1e-12);
    EXPECT_LE(RotationAngle(now.orientation, previous.orientation), 0.5 * 0.001 + 1e-9);
    previous = now;
    ++ticks;
  }
  EXPECT_TRUE(interp.AtTarget());
  EXPECT_EQ(ticks, 100);  // 1 cm at 0.1 m/s is the slower axis: 0.05 rad at 0.5 rad/s is also 100 ms
}

// A target whose orientation is a hair's breadth from the setpoint's must still count as reached: a stop that
// waits for setpoint_at_target would otherwise wait forever (seen on the twin: "target not reached in 10 s").
TEST(Interpolator, EveryTargetIsReached) {
  std::srand(7);
  auto uniform = [] { return 2.0 * std::rand() / RAND_MAX - 1.0; };
  int unreached = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    TargetInterpolator interp(MotionLimits{0.1, 0.5});
    Pose start;
    start.position_m = {0.5, 0.0, 0.2};
    start.orientation = Eigen::Quaterniond(uniform(), uniform(), uniform(), uniform()).normalized();
    interp.Reset(start);
    Pose target = start;
    target.position_m += 0.005 * Eigen::Vector3d(uniform(), uniform(), uniform());
    target.orientation = start.orientation * Eigen::Quaterniond(Eigen::AngleAxisd(
                                                 0.02 * uniform(), Eigen::Vector3d(uniform(), uniform(), uniform()).normalized()));
    interp.SetTarget(target);
    for (int tick = 0; tick < 200 && !interp.AtTarget(); ++tick) interp.Step(0.001);
    unreached += !interp.AtTarget();
  }
  EXPECT_EQ(unreached, 0);
}

TEST(Interpolator, ResetJumps) {
  TargetInterpolator interp(MotionLimits{0.1, 0.5});
  Pose p;
  p.position_m = {1, 2, 3};
  interp.Reset(p);
  EXPECT_TRUE(interp.AtTarget());
  EXPECT_DOUBLE_EQ(interp.setpoint().position_m.z(), 3.0);
}

}  // namespace
}  // namespace ecs_bridge
