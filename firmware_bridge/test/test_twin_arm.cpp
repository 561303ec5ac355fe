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

// A bridge on the twin link as RunTwin wires it, on an in-process bus.
struct BridgeOnTwinLink {
  BridgeConfig config = [] {
    auto c = InProcessTwinConfig();
    c.netft.counts_per_force = c.netft.counts_per_torque = 1e6;
    return c;
  }();
  lcm::LCM bus{"memq://"};
  TwinArm arm{bus, channels::kTwinArmState, channels::kTwinArmSetpoint, channels::kHeartbeat};
  netft::Client netft{config.netft};
  Bridge bridge{config, bus, arm, netft, std::vector<uint8_t>(32, 7)};

  BridgeOnTwinLink() {
    arm.set_on_tick([this] { bridge.Tick(arm.sim_time_s(), arm.utime()); });
    arm.set_on_repeat([this] { bridge.RepeatState(); });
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
  BridgeOnTwinLink link;
  auto& bus = link.bus;
  ASSERT_TRUE(bus.good());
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

TEST(TwinArm, TheBridgesStatesFallOnTheTwinsClockPeriods) {
  // ecs-sim publishes its clock every 1/clock_rate_hz from tick 0, after the bridge's answer; a job that holds the
  // clock reads the arm's state at those instants. A state schedule that drifts off them (a sum of 1/state_rate_hz
  // in floating point) sometimes publishes the period's state one tick late, after the clock: the job then acts on
  // a state a period old, or on the paused tick's repeat, as wall time decides.
  BridgeOnTwinLink link;
  auto& bus = link.bus;
  ASSERT_TRUE(bus.good());
  ASSERT_EQ(link.config.state_rate_hz, 200.0);  // states every 5 ticks
  std::vector<int64_t> ticks;
  struct Ticks {
    std::vector<int64_t>* ticks;
    void On(const lcm::ReceiveBuffer*, const std::string&, const ecs_lcm::robot_state_t* msg) {
      ticks->push_back((msg->utime - kEpochUtime) / 1000);
    }
  } sink{&ticks};
  bus.subscribe(channels::kRobotState, &Ticks::On, &sink);
  constexpr int64_t kLastTick = 60'000;  // a minute of twin time
  for (int64_t tick = 0; tick <= kLastTick; ++tick) PublishTick(bus, tick);
  ASSERT_EQ(ticks.size(), static_cast<size_t>(kLastTick / 5 + 1));
  for (size_t i = 0; i < ticks.size(); ++i) ASSERT_EQ(ticks[i], static_cast<int64_t>(5 * i)) << "state " << i;
}

}  // namespace
}  // namespace ecs_bridge
