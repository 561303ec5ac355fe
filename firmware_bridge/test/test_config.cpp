#include <gtest/gtest.h>

#include <string>

#include "ecs_bridge/config.hpp"
#include "twin_flags.hpp"

namespace ecs_bridge {
namespace {

TEST(Config, ParsesTheTwinConfigsFlags) {
  const BridgeConfig c = TwinConfig();
  EXPECT_EQ(c.backend, "twin");
  EXPECT_NE(c.lcm_url.find("ttl=0"), std::string::npos);
  EXPECT_GT(c.guard.max_force_n, 0);
  EXPECT_GE(c.state_rate_hz, 100);
  EXPECT_FALSE(c.netft_box.counts_per_force.has_value());  // the twin's box reports its own calibration
  EXPECT_GT(c.netft_box.calibration_timeout_s, 0);
  EXPECT_EQ(c.realtime_priority, 0);  // the twin runs in lockstep: no real-time scheduling
  EXPECT_GT(c.twin_link_timeout_s, 0.5);
  EXPECT_LT(c.guard.workspace_min_m.z(), c.guard.workspace_max_m.z());
  EXPECT_GT(c.franka.translational_stiffness_n_per_m, 0);  // the cell's arm
  EXPECT_EQ(c.fingerprint.size(), 64u);
}

TEST(Config, AFlagCarriesItsValueExactly) {
  const BridgeConfig c = TwinConfig({"--bridge.guard.max_force_n=12.5", "--bridge.netft.port=5000",
                                     "--bridge.guard.workspace_min_m=0.1,-0.2,0.30000000000000004"});
  EXPECT_DOUBLE_EQ(c.guard.max_force_n, 12.5);
  EXPECT_EQ(c.netft.port, 5000);
  EXPECT_EQ(c.guard.workspace_min_m.z(), 0.30000000000000004);  // Python's repr round-trips through strtod
}

void ExpectError(const std::vector<std::string>& args, const std::string& fragment) {
  try {
    ParseBridgeFlags(args);
    FAIL() << "no error; expected one naming " << fragment;
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

TEST(Config, ErrorsNameTheFlag) {
  ExpectError(TwinFlagsWith({"--bridge.guard.max_forse_n=1"}), "unknown flag --bridge.guard.max_forse_n");
  ExpectError(TwinFlagsWith({"--bridge.guard.max_force_n=abc"}), "--bridge.guard.max_force_n");
  ExpectError(TwinFlagsWith({"--bridge.guard.max_force_n=nan"}), "--bridge.guard.max_force_n");
  ExpectError(TwinFlagsWith({"--bridge.guard.max_force_n=1e999"}), "--bridge.guard.max_force_n");
  ExpectError(TwinFlagsWith({"--bridge.guard.max_force_n="}), "--bridge.guard.max_force_n");
  ExpectError(TwinFlagsWith({"--bridge.backend=robot"}), "--bridge.backend");
  ExpectError(TwinFlagsWith({"--bridge.realtime_priority=1.5"}), "--bridge.realtime_priority");
  ExpectError(TwinFlagsWith({"--bridge.tare_samples=4294967296"}), "--bridge.tare_samples");
  ExpectError(TwinFlagsWith({"--bridge.guard.workspace_min_m=1,1"}), "--bridge.guard.workspace_min_m");
  ExpectError(TwinFlagsWith({"--bridge.guard.workspace_min_m=1,x,1"}), "--bridge.guard.workspace_min_m");
  ExpectError(TwinFlagsWith({"nonsense"}), "expected --section.key=value");
  auto twice = TwinFlags();
  twice.push_back(twice.back());
  ExpectError(twice, "given twice");
}

TEST(Config, TheNetFtCountsAreAnOverrideOfBothOrNeither) {
  const BridgeConfig c = TwinConfig({"--bridge.netft.counts_per_force=1000", "--bridge.netft.counts_per_torque=2000"});
  EXPECT_EQ(*c.netft_box.counts_per_force, 1000.0);
  EXPECT_EQ(*c.netft_box.counts_per_torque, 2000.0);
  ExpectError(TwinFlagsWith({"--bridge.netft.counts_per_force=1000"}), "both or neither");
  ExpectError(TwinFlagsWith({"--bridge.netft.counts_per_force=x", "--bridge.netft.counts_per_torque=1"}),
              "--bridge.netft.counts_per_force");
}

TEST(Config, EveryFlagIsRequired) {
  const auto flags = TwinFlags();
  for (size_t skip = 0; skip < flags.size(); ++skip) {
    std::vector<std::string> fewer;
    for (size_t i = 0; i < flags.size(); ++i) {
      if (i != skip) fewer.push_back(flags[i]);
    }
    ExpectError(fewer, "missing flag " + flags[skip].substr(0, flags[skip].find('=')));
  }
}

}  // namespace
}  // namespace ecs_bridge
