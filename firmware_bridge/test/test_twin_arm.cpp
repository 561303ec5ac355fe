// The twin link's two paths: a new tick runs the bridge's control step; a repeat of the tick the twin is paused on
// re-sends the answer and runs on_repeat, where the bridge repeats its state. A job that holds the twin in place
// until it hears the bridge's first state (ecs_runtime ArmClient.arm) so hears it even if it subscribed after the
// state of tick 0 went out.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "ecs_bridge/arm.hpp"
#include "ecs_bridge/bridge.hpp"
#include "ecs_bridge/channels.hpp"
#include "ecs_lcm/arm_state_t.hpp"
#include "ecs_lcm/robot_state_t.hpp"
#include "twin_flags.hpp"

namespace ecs_bridge {
namespace {

constexpr int64_t kEpochUtime = 1'700'000'000'000'000;

void PublishTick(lcm::LCM& bus, int64_t tick) {
  ecs_lcm::arm_state_t state{};
  state.tick = tick;
  state.utime = kEpochUtime + tick * 1000;
  state.sim_time_s = tick * 1e-3;
  state.ee_position_m[0] = 0.5;
  state.ee_position_m[2] = 0.3;
  state.ee_quaternion_wxyz[0] = 1.0;
  bus.publish(channels::kTwinArmState, &state);
  while (bus.handleTimeout(0) > 0) {
  }
}

struct StateCounter {
  int states = 0;
  int64_t last_utime = 0;
  void On(const lcm::ReceiveBuffer*, const std::string&, const ecs_lcm::robot_state_t* msg) {
    ++states;
    last_utime = msg->utime;
  }
};

TEST(TwinArm, ARepeatedTickRunsOnRepeatNotTheControlStep) {
  lcm::LCM bus("memq://");
  ASSERT_TRUE(bus.good());
  TwinArm arm(bus, channels::kTwinArmState, channels::kTwinArmSetpoint, channels::kHeartbeat);
  int ticks = 0, repeats = 0;
  arm.set_on_tick([&] { ++ticks; });
  arm.set_on_repeat([&] { ++repeats; });
  PublishTick(bus, 0);
  EXPECT_EQ(ticks, 1);
  EXPECT_EQ(repeats, 0);
  PublishTick(bus, 0);  // the twin is paused on tick 0 and says it again
  PublishTick(bus, 0);
  EXPECT_EQ(ticks, 1);
  EXPECT_EQ(repeats, 2);
  PublishTick(bus, 1);
  EXPECT_EQ(ticks, 2);
  EXPECT_EQ(repeats, 2);
}

TEST(TwinArm, TheBridgeRepeatsItsStateOfThePausedTick) {
  auto config = InProcessTwinConfig();
  config.netft.counts_per_force = config.netft.counts_per_torque = 1e6;
  lcm::LCM bus("memq://");
  ASSERT_TRUE(bus.good());
  TwinArm arm(bus, channels::kTwinArmState, channels::kTwinArmSetpoint, channels::kHeartbeat);
  netft::Client netft(config.netft);
  Bridge bridge(config, bus, arm, netft, std::vector<uint8_t>(32, 7));
  arm.set_on_tick([&] { bridge.Tick(arm.sim_time_s(), arm.utime()); });
  arm.set_on_repeat([&] { bridge.RepeatState(); });
  StateCounter counter;
  bus.subscribe(channels::kRobotState, &StateCounter::On, &counter);
  PublishTick(bus, 0);
  while (bus.handleTimeout(0) > 0) {
  }
  const int after_first = counter.states;
  EXPECT_EQ(after_first, 1);  // the state of tick 0 (a job that subscribes later misses it) ...
  PublishTick(bus, 0);
  while (bus.handleTimeout(0) > 0) {
  }
  EXPECT_EQ(counter.states, after_first + 1);  // ... and again while the twin repeats tick 0
  EXPECT_EQ(counter.last_utime, kEpochUtime);  // stamped with the paused tick's time
}

}  // namespace
}  // namespace ecs_bridge
