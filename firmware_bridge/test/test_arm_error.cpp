// An error the arm reports itself (a libfranka reflex: ArmState::error) latches the guard and a FAULT_ARM_REFLEX;
// only an operator's REQUEST_RECOVER reaches the arm's recovery, and once the arm says it recovered the fault
// clears and the guard can be armed again. Backend-independent: a scripted arm on a memq:// bus.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "ecs_bridge/arm.hpp"
#include "ecs_bridge/auth.hpp"
#include "ecs_bridge/bridge.hpp"
#include "ecs_bridge/channels.hpp"
#include "ecs_lcm/bridge_request_t.hpp"
#include "ecs_lcm/fault_t.hpp"
#include "twin_flags.hpp"

namespace ecs_bridge {
namespace {

using ecs_lcm::fault_t;

class ScriptedArm final : public ArmBackend {
 public:
  ScriptedArm() {
    state_.valid = true;
    state_.pose.position_m = {0.5, 0.0, 0.3};
    state_.pose.orientation = Eigen::Quaterniond::Identity();
  }
  const char* name() const override { return "scripted"; }
  const ArmState& state() const override { return state_; }
  void SendSetpoint(const Pose&, int64_t) override {}
  void Recover() override { ++recoveries; }
  int64_t rejected_states() const override { return 0; }

  ArmState state_;
  int recoveries = 0;
};

struct Faults {
  void On(const lcm::ReceiveBuffer*, const std::string&, const fault_t* msg) { seen.push_back(*msg); }
  std::vector<fault_t> seen;
};

class ArmError : public ::testing::Test {
 protected:
  ArmError() : config_(WithCounts(InProcessTwinConfig())), bus_("memq://"), netft_(config_.netft),
               bridge_(config_, bus_, arm_, netft_, key_) {
    bus_.subscribe(channels::kFault, &Faults::On, &faults_);
  }
  static BridgeConfig WithCounts(BridgeConfig c) {
    c.netft.counts_per_force = c.netft.counts_per_torque = 1e6;  // no box here
    return c;
  }
  void Tick() {
    now_s_ += 0.001;
    now_utime_ += 1000;
    bridge_.Tick(now_s_, now_utime_);
    while (bus_.handleTimeout(0) > 0) {
    }
  }
  void Request(int8_t request) {
    ecs_lcm::bridge_request_t msg{};
    msg.utime = now_utime_;
    msg.session_id = 7;
    msg.request = request;
    msg.reason = "test";
    SignMac(msg, key_);
    bus_.publish(channels::kBridgeRequest, &msg);
    while (bus_.handleTimeout(0) > 0) {
    }
    Tick();
  }
  bool Saw(int32_t code, const std::string& fragment) const {
    for (const auto& f : faults_.seen) {
      if (f.code == code && f.message.find(fragment) != std::string::npos) return true;
    }
    return false;
  }

  std::vector<uint8_t> key_ = std::vector<uint8_t>(32, 7);
  BridgeConfig config_;
  lcm::LCM bus_;
  ScriptedArm arm_;
  netft::Client netft_;
  Bridge bridge_;
  Faults faults_;
  double now_s_ = 100.0;
  int64_t now_utime_ = 1'000'000'000;
};

TEST_F(ArmError, AReflexLatchesUntilRecoveredAndOnlyARequestRecovers) {
  Tick();
  arm_.state_.error = "libfranka: Motion aborted by reflex! [\"cartesian_reflex\"]";
  Tick();
  ASSERT_TRUE(Saw(fault_t::FAULT_ARM_REFLEX, "cartesian_reflex")) << "no reflex fault";
  EXPECT_EQ(bridge_.guard().state(), GuardState::kFault);
  const auto reported = faults_.seen.size();
  for (int i = 0; i < 100; ++i) Tick();
  EXPECT_EQ(faults_.seen.size(), reported) << "a latched reflex is reported once";
  EXPECT_EQ(arm_.recoveries, 0) << "nothing recovers by itself";

  Request(ecs_lcm::bridge_request_t::REQUEST_ARM);
  EXPECT_TRUE(Saw(fault_t::FAULT_COMMAND_REJECTED, "the arm is in error")) << "armed while in reflex";

  Request(ecs_lcm::bridge_request_t::REQUEST_RECOVER);
  EXPECT_EQ(arm_.recoveries, 1);
  arm_.state_.error.clear();  // the backend's automaticErrorRecovery succeeded
  Tick();
  EXPECT_TRUE(Saw(fault_t::FAULT_CLEARED, "recovered from: libfranka: Motion aborted by reflex"));
  faults_.seen.clear();
  Request(ecs_lcm::bridge_request_t::REQUEST_ARM);
  EXPECT_FALSE(Saw(fault_t::FAULT_COMMAND_REJECTED, "the arm is in error"));
}

}  // namespace
}  // namespace ecs_bridge
