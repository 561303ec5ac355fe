#include <gtest/gtest.h>

#include "ecs_bridge/silence_timer.hpp"

namespace ecs_bridge {
namespace {

TEST(SilenceTimer, ChecksAtTheControlRateAddUp) {
  SilenceTimer timer(0.01);
  timer.Heard(100.0);
  double silent = 0;
  for (int tick = 1; tick <= 86; ++tick) silent = timer.Check(100.0 + tick * 0.001);
  EXPECT_NEAR(silent, 0.086, 1e-9);  // a source gone for 86 ms at 1 kHz checks: past an 85 ms limit
}

TEST(SilenceTimer, AStallOfTheListenerCountsOnlyTheCap) {
  SilenceTimer timer(0.01);
  timer.Heard(100.0);
  EXPECT_NEAR(timer.Check(100.150), 0.01, 1e-9);  // the host paused us for 150 ms: we could not have heard it
  EXPECT_NEAR(timer.Check(100.151), 0.011, 1e-9);
}

TEST(SilenceTimer, HearingResetsAndTimeNeverRunsBackwards) {
  SilenceTimer timer(0.01);
  timer.Heard(5.0);
  timer.Check(5.005);
  timer.Heard(5.006);
  EXPECT_DOUBLE_EQ(timer.silent_s(), 0.0);
  EXPECT_DOUBLE_EQ(timer.Check(5.000), 0.0);
}

TEST(SilenceTimer, TheFirstCheckStartsTheCount) {
  SilenceTimer timer(0.01);
  EXPECT_DOUBLE_EQ(timer.Check(42.0), 0.0);
  EXPECT_NEAR(timer.Check(42.004), 0.004, 1e-12);
}

}  // namespace
}  // namespace ecs_bridge
