// Every guard rule, with a case that passes and a case that fails.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "ecs_bridge/guard.hpp"
#include "twin_flags.hpp"
#include "ecs_lcm/robot_state_t.hpp"

namespace ecs_bridge {
namespace {

constexpr int64_t kSession = 42;
constexpr double kNow = 100.0;           // steady clock, s
constexpr int64_t kWall = 1'700'000'000'000'000;  // us

class GuardTest : public ::testing::Test {
 protected:
  void SetUp() override { ASSERT_TRUE(guard.Arm(kSession, 1.0, kNow)); }

  GuardInputs Inputs(double dt = 0.0) const {
    GuardInputs in;
    in.now_steady_s = kNow + dt;
    in.now_wall_utime = kWall + static_cast<int64_t>(dt * 1e6);
    in.measured.position_m = {0.5, 0.0, 0.2};
    in.force_n = 2.0;
    return in;
  }
  TargetCommand Good(int64_t seq = 1) const {
    TargetCommand c;
    c.session_id = kSession;
    c.seq = seq;
    c.sent_utime = kWall;
    c.receipt_steady_s = kNow;
    c.max_age_s = 0.2;
    c.pose.position_m = {0.505, 0.0, 0.2};
    return c;
  }

  GuardLimits limits = TwinConfig().guard;
  CommandGuard guard{limits};
};

TEST_F(GuardTest, AcceptsAGoodTarget) {
  EXPECT_EQ(guard.Offer(Good(), Inputs()), Rejection::kNone);
  EXPECT_EQ(guard.last_accepted_seq(), 1);
  EXPECT_EQ(guard.state(), GuardState::kArmed);
}

TEST_F(GuardTest, ArmedOnlyForItsSession) {
  CommandGuard disarmed{limits};
  EXPECT_EQ(disarmed.Offer(Good(), Inputs()), Rejection::kNotArmed);
  auto other = Good();
  other.session_id = kSession + 1;
  EXPECT_EQ(guard.Offer(other, Inputs()), Rejection::kWrongSession);
  guard.Disarm();
  EXPECT_EQ(guard.Offer(Good(), Inputs()), Rejection::kNotArmed);
}

TEST_F(GuardTest, SequenceMustIncrease) {
  EXPECT_EQ(guard.Offer(Good(5), Inputs()), Rejection::kNone);
  EXPECT_EQ(guard.Offer(Good(5), Inputs()), Rejection::kOldSequence);
  EXPECT_EQ(guard.Offer(Good(4), Inputs()), Rejection::kOldSequence);
  EXPECT_EQ(guard.Offer(Good(6), Inputs()), Rejection::kNone);
}

TEST_F(GuardTest, AgeSinceReceiptOnTheSteadyClock) {
  auto c = Good();
  EXPECT_EQ(guard.Offer(c, Inputs(0.19)), Rejection::kNone);
  c = Good(2);
  c.sent_utime = kWall + 210'000;  // stamp looks fresh at the check time ...
  EXPECT_EQ(guard.Offer(c, Inputs(0.21)), Rejection::kTooOld);  // ... but it was received 0.21 s ago
}

TEST_F(GuardTest, AgeByItsOwnTimestamp) {
  auto c = Good();
  c.sent_utime = kWall - 300'000;  // sent 0.3 s before it arrived
  EXPECT_EQ(guard.Offer(c, Inputs()), Rejection::kTooOld);
  c.sent_utime = kWall + 300'000;  // from the future: clocks disagree
  EXPECT_EQ(guard.Offer(c, Inputs()), Rejection::kTooOld);
  c.sent_utime = kWall - 100'000;
  EXPECT_EQ(guard.Offer(c, Inputs()), Rejection::kNone);
}

TEST_F(GuardTest, MaxAgeIsCappedByTheBridge) {
  auto c = Good();
  c.max_age_s = 100.0;
  EXPECT_EQ(guard.Offer(c, Inputs(limits.max_command_age_s + 0.01)), Rejection::kTooOld);
  c.max_age_s = 0.0;
  EXPECT_EQ(guard.Offer(c, Inputs()), Rejection::kTooOld);
}

TEST_F(GuardTest, EveryNumberFinite) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  auto c = Good();
  c.pose.position_m.x() = nan;
  EXPECT_EQ(guard.Offer(c, Inputs()), Rejection::kNotFinite);
  c = Good();
  c.pose.orientation = Eigen::Quaterniond(nan, 0, 0, 0);
  EXPECT_EQ(guard.Offer(c, Inputs()), Rejection::kNotFinite);
  c = Good();
  c.pose.orientation = Eigen::Quaterniond(2.0, 0, 0, 0);  // not unit
  EXPECT_EQ(guard.Offer(c, Inputs()), Rejection::kNotFinite);
  c = Good();
  c.max_age_s = std::numeric_limits<double>::infinity();
  EXPECT_EQ(guard.Offer(c, Inputs()), Rejection::kNotFinite);
}

TEST_F(GuardTest, StepFromTheMeasuredPose) {
  auto c = Good();
  c.pose.position_m = Inputs().measured.position_m + Eigen::Vector3d(0.029, 0, 0);
  EXPECT_EQ(guard.Offer(c, Inputs()), Rejection::kNone);
  c = Good(2);
  c.pose.position_m = Inputs().measured.position_m + Eigen::Vector3d(0.0, 0.1, 0);  // a 10 cm jump
  EXPECT_EQ(guard.Offer(c, Inputs()), Rejection::kStepTooLarge);
  c = Good(3);
  c.pose.orientation = Eigen::Quaterniond(Eigen::AngleAxisd(0.25, Eigen::Vector3d::UnitZ()));
  EXPECT_EQ(guard.Offer(c, Inputs()), Rejection::kStepTooLarge);
  c.pose.orientation = Eigen::Quaterniond(Eigen::AngleAxisd(0.15, Eigen::Vector3d::UnitZ()));
  EXPECT_EQ(guard.Offer(c, Inputs()), Rejection::kNone);
}

TEST_F(GuardTest, InsideTheWorkspace) {
  auto in = Inputs();
  in.measured.position_m = {0.5, 0.0, limits.workspace_min_m.z() + 0.005};
  auto c = Good();
  c.pose.position_m = in.measured.position_m - Eigen::Vector3d(0, 0, 0.01);  // below the floor of the box
  EXPECT_EQ(guard.Offer(c, in), Rejection::kOutsideWorkspace);
  c.pose.position_m = in.measured.position_m + Eigen::Vector3d(0, 0, 0.01);
  EXPECT_EQ(guard.Offer(c, in), Rejection::kNone);
}

TEST_F(GuardTest, ForceUnderTheLimit) {
  auto in = Inputs();
  in.force_n = limits.max_force_n + 1.0;
  EXPECT_EQ(guard.Offer(Good(), in), Rejection::kForceLimit);
  in.force_n = limits.max_force_n - 1.0;
  EXPECT_EQ(guard.Offer(Good(), in), Rejection::kNone);
}

TEST_F(GuardTest, ForceOverTheLimitLatchesUntilReArmed) {
  auto in = Inputs();
  in.force_n = limits.max_force_n + 5.0;
  EXPECT_TRUE(guard.Tick(in));
  EXPECT_EQ(guard.state(), GuardState::kFault);
  EXPECT_EQ(guard.Offer(Good(), Inputs()), Rejection::kFaultLatched);
  guard.Disarm();  // disarming does not clear a fault
  EXPECT_EQ(guard.state(), GuardState::kFault);
  EXPECT_FALSE(guard.Arm(kSession + 1, limits.max_force_n + 1.0, kNow));  // not while the force is still high
  EXPECT_FALSE(guard.Arm(kSession, 1.0, kNow));  // nor for the session the fault ended
  EXPECT_TRUE(guard.Arm(kSession + 1, 1.0, kNow));
  auto c = Good();
  c.session_id = kSession + 1;
  EXPECT_EQ(guard.Offer(c, Inputs()), Rejection::kNone);
}

TEST_F(GuardTest, OneArmingOneSession) {
  EXPECT_EQ(guard.Offer(Good(1), Inputs()), Rejection::kNone);
  EXPECT_TRUE(guard.Arm(kSession, 1.0, kNow));  // asked again (a retry, or a replay within the command age)
  EXPECT_EQ(guard.last_accepted_seq(), 1);      // ... keeps the sequence: replayed targets stay old
  EXPECT_EQ(guard.Offer(Good(1), Inputs()), Rejection::kOldSequence);
  EXPECT_TRUE(guard.Arm(kSession + 1, 1.0, kNow));
  EXPECT_FALSE(guard.Arm(kSession, 1.0, kNow));  // an ended session never comes back
  guard.Disarm();
  EXPECT_FALSE(guard.Arm(kSession + 1, 1.0, kNow));
  EXPECT_TRUE(guard.SessionUsed(kSession) && guard.SessionUsed(kSession + 1) && !guard.SessionUsed(kSession + 2));
}

TEST_F(GuardTest, NoCommandForExpireHolds) {
  EXPECT_EQ(guard.Offer(Good(), Inputs()), Rejection::kNone);
  EXPECT_FALSE(guard.Tick(Inputs(limits.expire_s - 0.1)));
  EXPECT_EQ(guard.state(), GuardState::kArmed);
  EXPECT_TRUE(guard.Tick(Inputs(limits.expire_s + 0.1)));
  EXPECT_EQ(guard.state(), GuardState::kHolding);
  auto c = Good(2);
  c.sent_utime = kWall + static_cast<int64_t>((limits.expire_s + 0.1) * 1e6);
  c.receipt_steady_s = kNow + limits.expire_s + 0.1;
  EXPECT_EQ(guard.Offer(c, Inputs(limits.expire_s + 0.1)), Rejection::kNone);  // a fresh target resumes
  EXPECT_EQ(guard.state(), GuardState::kArmed);
}

TEST_F(GuardTest, ExternalFaultLatches) {
  guard.LatchFault();
  EXPECT_EQ(guard.Offer(Good(), Inputs()), Rejection::kFaultLatched);
}

TEST(GuardCodes, MatchTheLcmConstants) {
  using S = ecs_lcm::robot_state_t;
  EXPECT_EQ(static_cast<int8_t>(Rejection::kNotArmed), S::REJECT_NOT_ARMED);
  EXPECT_EQ(static_cast<int8_t>(Rejection::kWrongSession), S::REJECT_WRONG_SESSION);
  EXPECT_EQ(static_cast<int8_t>(Rejection::kOldSequence), S::REJECT_OLD_SEQUENCE);
  EXPECT_EQ(static_cast<int8_t>(Rejection::kTooOld), S::REJECT_TOO_OLD);
  EXPECT_EQ(static_cast<int8_t>(Rejection::kNotFinite), S::REJECT_NOT_FINITE);
  EXPECT_EQ(static_cast<int8_t>(Rejection::kStepTooLarge), S::REJECT_STEP_TOO_LARGE);
  EXPECT_EQ(static_cast<int8_t>(Rejection::kOutsideWorkspace), S::REJECT_OUTSIDE_WORKSPACE);
  EXPECT_EQ(static_cast<int8_t>(Rejection::kForceLimit), S::REJECT_FORCE_LIMIT);
  EXPECT_EQ(static_cast<int8_t>(Rejection::kFaultLatched), S::REJECT_FAULT_LATCHED);
  EXPECT_EQ(static_cast<int8_t>(GuardState::kHolding), S::GUARD_HOLDING);
  EXPECT_EQ(static_cast<int8_t>(GuardState::kFault), S::GUARD_FAULT);
}

}  // namespace
}  // namespace ecs_bridge
