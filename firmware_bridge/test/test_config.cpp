#include <gtest/gtest.h>

#include <fstream>
#include <string>

#include "ecs_bridge/config.hpp"

namespace ecs_bridge {
namespace {

const std::string kTwinConfig = std::string(ECS_SOURCE_DIR) + "/ecs_runtime/configs/twin.toml";

TEST(Config, LoadsTheTwinConfig) {
  const BridgeConfig c = LoadBridgeConfig(kTwinConfig, {});
  EXPECT_EQ(c.backend, "twin");
  EXPECT_NE(c.lcm_url.find("ttl=0"), std::string::npos);
  EXPECT_GT(c.guard.max_force_n, 0);
  EXPECT_GE(c.state_rate_hz, 100);
  EXPECT_NE(c.netft.counts_per_force, c.netft.counts_per_torque);
  EXPECT_EQ(c.realtime_priority, 0);  // the twin runs in lockstep: no real-time scheduling
  EXPECT_GT(c.twin_link_timeout_s, 0.5);
}

TEST(Config, LoadsTheHardwareConfigThroughExtends) {
  const BridgeConfig twin = LoadBridgeConfig(kTwinConfig, {});
  const BridgeConfig c =
      LoadBridgeConfig(std::string(ECS_SOURCE_DIR) + "/ecs_runtime/configs/hardware.toml", {"bridge.tare_samples=7"});
  EXPECT_EQ(c.backend, "franka");
  EXPECT_EQ(c.robot_ip, "172.16.0.2");
  EXPECT_EQ(c.netft.host, "192.168.1.1");
  EXPECT_EQ(c.netft.port, twin.netft.port);  // the rest of [bridge.netft] comes from twin.toml
  EXPECT_DOUBLE_EQ(c.guard.max_force_n, twin.guard.max_force_n);
  EXPECT_EQ(c.tare_samples, 7);
  EXPECT_GT(c.realtime_priority, 0);  // the Panda's control loop is real-time work
  EXPECT_LT(c.franka.arm_link_timeout_s, 0.1);
}

TEST(Config, AnExtendsLoopIsAnError) {
  const std::string dir = ::testing::TempDir();
  std::ofstream(dir + "/loop_a.toml") << "extends = \"loop_b.toml\"\n";
  std::ofstream(dir + "/loop_b.toml") << "extends = \"loop_a.toml\"\n";
  try {
    LoadBridgeConfig(dir + "/loop_a.toml", {});
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("loops back"), std::string::npos) << e.what();
  }
}

TEST(Config, OverridesApply) {
  const BridgeConfig c = LoadBridgeConfig(kTwinConfig, {"bridge.guard.max_force_n=12.5", "bridge.netft.port=5000",
                                                        "bridge.realtime_priority=0"});
  EXPECT_DOUBLE_EQ(c.guard.max_force_n, 12.5);
  EXPECT_EQ(c.netft.port, 5000);
  EXPECT_EQ(c.realtime_priority, 0);
}

void ExpectError(const std::vector<std::string>& overrides, const std::string& fragment) {
  try {
    LoadBridgeConfig(kTwinConfig, overrides);
    FAIL() << "no error for " << overrides[0];
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

TEST(Config, ErrorsNameTheKey) {
  ExpectError({"bridge.guard.max_forse_n=1"}, "bridge.guard.max_forse_n");
  ExpectError({"bridge.guard.max_force_n=-1"}, "bridge.guard.max_force_n");
  ExpectError({"bridge.guard.max_force_n=abc"}, "bridge.guard.max_force_n");
  ExpectError({"bridge.backend=robot"}, "bridge.backend");
  ExpectError({"bridge.state_rate_hz=50"}, "bridge.state_rate_hz");
  ExpectError({"bridge.realtime_priority=100"}, "bridge.realtime_priority");
  ExpectError({"bridge.realtime_priority=-1"}, "bridge.realtime_priority");
  ExpectError({"bridge.realtime_priority=1.5"}, "bridge.realtime_priority");
  ExpectError({"bridge.guard.workspace_min_m=[1, 1]"}, "bridge.guard.workspace_min_m");
  ExpectError({"nonsense"}, "expected key=value");
}

TEST(Config, UnknownKeyInTheFile) {
  const std::string path = ::testing::TempDir() + "/bridge_bad.toml";
  {
    std::ifstream in(kTwinConfig);
    std::ofstream out(path);
    out << in.rdbuf() << "\n[bridge.extra]\nvalue = 1\n";
  }
  try {
    LoadBridgeConfig(path, {});
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("bridge.extra"), std::string::npos) << e.what();
  }
}

TEST(Config, TheLcmUrlMustKeepTtlZero) {
  EXPECT_NO_THROW(CheckLcmUrl("udpm://239.255.76.67:7667?ttl=0"));
  EXPECT_NO_THROW(CheckLcmUrl("udpm://239.255.76.67:7667"));
  EXPECT_NO_THROW(CheckLcmUrl("udpm://239.255.76.67:7667?recv_buf_size=2097152&ttl=0"));
  EXPECT_NO_THROW(CheckLcmUrl("memq://"));
  // Matched as text, each of these once passed for "ttl=0".
  for (const char* url : {"udpm://239.255.76.67:7667?ttl=01", "udpm://239.255.76.67:7667?ttl=0&ttl=1",
                          "udpm://239.255.76.67:7667?ttl=10", "udpm://239.255.76.67:7667?ttl=1&x=ttl=0",
                          "udpm://239.255.76.67:7667?ttl="}) {
    EXPECT_THROW(CheckLcmUrl(url), ConfigError) << url;
  }
}

TEST(Config, MissingFile) { EXPECT_THROW(LoadBridgeConfig("/no/such/file.toml", {}), ConfigError); }

}  // namespace
}  // namespace ecs_bridge
