// No datagram ends firmware_bridge: every type it subscribes to, through its real handlers on a memq:// bus, takes
// random and mutated inputs (truncations, bit flips, negative and huge lengths behind a valid fingerprint).
// The inputs are drawn from ECS_FUZZ_SEED (printed; default: a new seed each run), kInputsPerChannel per channel.
#include <gtest/gtest.h>
#include <poll.h>
#include <sys/socket.h>

#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "ecs_bridge/arm.hpp"
#include "ecs_bridge/bridge.hpp"
#include "ecs_bridge/channels.hpp"
#include "ecs_bridge/config.hpp"
#include "twin_flags.hpp"
#include "ecs_bridge/netft.hpp"
#include "ecs_lcm/bridge_request_t.hpp"
#include "ecs_lcm/ee_target_t.hpp"

namespace ecs_bridge {
namespace {

constexpr int kInputsPerChannel = 10000;

template <typename Msg>
std::vector<uint8_t> Encode(Msg& msg) {
  std::vector<uint8_t> out(static_cast<size_t>(msg.getEncodedSize()));
  msg.encode(out.data(), 0, static_cast<int>(out.size()));
  return out;
}

std::vector<uint8_t> Mutate(std::mt19937& rng, std::vector<uint8_t> base) {
  auto pick = [&](int n) { return static_cast<int>(rng() % static_cast<unsigned>(n)); };
  constexpr int kFingerprint = 8;
  switch (pick(6)) {
    case 0: {  // random bytes behind the right fingerprint
      base.resize(kFingerprint);
      for (int i = pick(64); i > 0; --i) base.push_back(static_cast<uint8_t>(rng()));
      break;
    }
    case 1:  // truncated
      base.resize(static_cast<size_t>(pick(static_cast<int>(base.size()) + 1)));
      break;
    case 2:  // bit flips
      for (int k = 1 + pick(7); k > 0 && base.size() > kFingerprint; --k) {
        base[kFingerprint + pick(static_cast<int>(base.size()) - kFingerprint)] ^= static_cast<uint8_t>(1u << pick(8));
      }
      break;
    case 3:  // a length or count overwritten: negative, huge
      if (base.size() >= kFingerprint + 4) {
        const int32_t values[] = {-1, INT32_MIN, INT32_MAX, 1 << 20, static_cast<int32_t>(rng())};
        const uint32_t v = static_cast<uint32_t>(values[pick(5)]);
        const int at = kFingerprint + pick(static_cast<int>(base.size()) - kFingerprint - 3);
        for (int i = 0; i < 4; ++i) base[at + i] = static_cast<uint8_t>(v >> (24 - 8 * i));
      }
      break;
    case 4:  // extended with garbage
      for (int i = 1 + pick(31); i > 0; --i) base.push_back(static_cast<uint8_t>(rng()));
      break;
    default:  // pure noise
      base.assign(static_cast<size_t>(pick(48)), 0);
      for (auto& b : base) b = static_cast<uint8_t>(rng());
  }
  return base;
}

TEST(Fuzz, NoDatagramEscapesTheBridgesHandlers) {
  const char* env = std::getenv("ECS_FUZZ_SEED");
  const unsigned seed = env ? static_cast<unsigned>(std::strtoul(env, nullptr, 10)) : std::random_device{}();
  std::printf("ECS_FUZZ_SEED=%u\n", seed);
  std::mt19937 rng(seed);

  auto config = InProcessTwinConfig();
  config.netft.counts_per_force = config.netft.counts_per_torque = 1e6;  // no box here to read them from
  lcm::LCM bus("memq://");
  ASSERT_TRUE(bus.good());
  TwinArm arm(bus, channels::kTwinArmState, channels::kTwinArmSetpoint, channels::kHeartbeat);
  netft::Client netft(config.netft);  // its box address is the held port: its start requests reach no box
  Bridge bridge(config, bus, arm, netft, std::vector<uint8_t>(32, 7));

  ecs_lcm::ee_target_t target{};
  target.quaternion_wxyz[0] = 1.0;
  ecs_lcm::bridge_request_t request{};
  request.reason = "fuzz";
  ecs_lcm::arm_state_t state{};
  state.ee_quaternion_wxyz[0] = 1.0;
  ecs_lcm::heartbeat_t heartbeat{};
  heartbeat.process = "ecs-sim";
  heartbeat.detail = "fuzz";
  const std::vector<std::pair<std::string, std::vector<uint8_t>>> channels_and_samples = {
      {channels::kEeTarget, Encode(target)},
      {channels::kBridgeRequest, Encode(request)},
      {channels::kTwinArmState, Encode(state)},
      {channels::kHeartbeat, Encode(heartbeat)},
  };
  for (const auto& [channel, sample] : channels_and_samples) {
    for (int i = 0; i < kInputsPerChannel; ++i) {
      const auto data = Mutate(rng, sample);
      bus.publish(channel, data.data(), static_cast<unsigned>(data.size()));
      while (bus.handleTimeout(0) > 0) {
      }
    }
  }
  EXPECT_GT(bridge.stats().malformed_messages, 0);
  EXPECT_GT(arm.rejected_states(), 0);
}

// A Bridge made in a test talks to a box address no box serves: its start and stop requests land on the port this
// test process holds, never on the twin's own port, where a stack running on the host listens.
TEST(TestIsolation, ABridgeInATestSendsItsBoxRequestsToTheHeldPort) {
  const auto& held = HeldLoopbackPort();
  auto config = InProcessTwinConfig();
  config.netft.counts_per_force = config.netft.counts_per_torque = 1e6;
  EXPECT_NE(config.netft.port, TwinConfig().netft.port);
  uint8_t buf[64];
  while (::recv(held.fd, buf, sizeof(buf), MSG_DONTWAIT) > 0) {
  }
  lcm::LCM bus("memq://");
  TwinArm arm(bus, channels::kTwinArmState, channels::kTwinArmSetpoint, channels::kHeartbeat);
  netft::Client netft(config.netft);
  Bridge bridge(config, bus, arm, netft, std::vector<uint8_t>(32, 7));
  bridge.Shutdown(0);  // "NetFT stop sent"
  pollfd pfd{held.fd, POLLIN, 0};
  ASSERT_EQ(::poll(&pfd, 1, 5000), 1) << "the stop request did not reach the held port";
  EXPECT_GT(::recv(held.fd, buf, sizeof(buf), 0), 0);
}

}  // namespace
}  // namespace ecs_bridge
