// Round-trips every generated C++ type through encode/decode, and checks the channel header builds.
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "ecs_bridge/channels.hpp"
#include "ecs_lcm/bridge_request_t.hpp"
#include "ecs_lcm/contact_state_t.hpp"
#include "ecs_lcm/ee_target_t.hpp"
#include "ecs_lcm/fault_t.hpp"
#include "ecs_lcm/heartbeat_t.hpp"
#include "ecs_lcm/planner_status_t.hpp"
#include "ecs_lcm/point_cloud_t.hpp"
#include "ecs_lcm/robot_state_t.hpp"
#include "ecs_lcm/wrench_t.hpp"

namespace {

template <typename Msg>
Msg RoundTrip(const Msg& in) {
  std::vector<uint8_t> buf(in.getEncodedSize());
  EXPECT_EQ(in.encode(buf.data(), 0, static_cast<int>(buf.size())), static_cast<int>(buf.size()));
  Msg out;
  EXPECT_EQ(out.decode(buf.data(), 0, static_cast<int>(buf.size())), static_cast<int>(buf.size()));
  return out;
}

TEST(LcmTypes, RobotState) {
  ecs_lcm::robot_state_t m{};
  m.utime = 1700000000000001;
  m.session_id = 7;
  m.ee_position_m[2] = 0.25;
  m.ee_quaternion_wxyz[0] = 1.0;
  m.guard_state = ecs_lcm::robot_state_t::GUARD_HOLDING;
  m.last_rejection = ecs_lcm::robot_state_t::REJECT_STEP_TOO_LARGE;
  auto out = RoundTrip(m);
  EXPECT_EQ(out.utime, m.utime);
  EXPECT_EQ(out.session_id, 7);
  EXPECT_DOUBLE_EQ(out.ee_position_m[2], 0.25);
  EXPECT_EQ(out.guard_state, ecs_lcm::robot_state_t::GUARD_HOLDING);
  EXPECT_EQ(out.last_rejection, ecs_lcm::robot_state_t::REJECT_STEP_TOO_LARGE);
}

TEST(LcmTypes, Wrench) {
  ecs_lcm::wrench_t m{};
  m.frame = "ft_sensor";
  m.force_n[2] = -9.81;
  m.rdt_sequence = 4294967295LL;  // the largest uint32 the box sends must survive widening
  auto out = RoundTrip(m);
  EXPECT_EQ(out.frame, "ft_sensor");
  EXPECT_DOUBLE_EQ(out.force_n[2], -9.81);
  EXPECT_EQ(out.rdt_sequence, 4294967295LL);
}

TEST(LcmTypes, PointCloud) {
  ecs_lcm::point_cloud_t m{};
  m.frame = "camera";
  m.num_points = 2;
  m.num_bytes = 24;
  m.data.assign(24, 0xAB);
  auto out = RoundTrip(m);
  EXPECT_EQ(out.num_bytes, 24);
  EXPECT_EQ(out.data, m.data);
}

TEST(LcmTypes, EeTarget) {
  ecs_lcm::ee_target_t m{};
  m.seq = 42;
  m.max_age_s = 0.2;
  m.quaternion_wxyz[0] = 1.0;
  auto out = RoundTrip(m);
  EXPECT_EQ(out.seq, 42);
  EXPECT_DOUBLE_EQ(out.max_age_s, 0.2);
}

TEST(LcmTypes, BridgeRequest) {
  ecs_lcm::bridge_request_t m{};
  m.session_id = 3;
  m.request = ecs_lcm::bridge_request_t::REQUEST_RECOVER;
  m.reason = "operator";
  auto out = RoundTrip(m);
  EXPECT_EQ(out.request, ecs_lcm::bridge_request_t::REQUEST_RECOVER);
  EXPECT_EQ(out.reason, "operator");
}

TEST(LcmTypes, ContactState) {
  ecs_lcm::contact_state_t m{};
  m.producer = "rigid";
  m.num_steps = 2;
  m.contact_probability = {0.9f, 0.1f};
  m.line_world_m = {std::vector<double>(6, 0.5), std::vector<double>(6, -0.5)};
  m.wrench = {std::vector<double>(6, 1.0), std::vector<double>(6, 2.0)};
  auto out = RoundTrip(m);
  ASSERT_EQ(out.num_steps, 2);
  EXPECT_FLOAT_EQ(out.contact_probability[1], 0.1f);
  EXPECT_DOUBLE_EQ(out.line_world_m[1][5], -0.5);
  EXPECT_DOUBLE_EQ(out.wrench[1][0], 2.0);
}

TEST(LcmTypes, PlannerStatus) {
  ecs_lcm::planner_status_t m{};
  m.num_samples = 1024;
  m.horizon = 3;
  m.model = "onnx:full";
  m.action[5] = 0.01;
  auto out = RoundTrip(m);
  EXPECT_EQ(out.num_samples, 1024);
  EXPECT_EQ(out.model, "onnx:full");
  EXPECT_DOUBLE_EQ(out.action[5], 0.01);
}

TEST(LcmTypes, HeartbeatAndFault) {
  ecs_lcm::heartbeat_t h{};
  h.process = "firmware_bridge";
  h.seq = 9;
  EXPECT_EQ(RoundTrip(h).process, "firmware_bridge");
  ecs_lcm::fault_t f{};
  f.source = "firmware_bridge";
  f.code = ecs_lcm::fault_t::FAULT_FORCE_LIMIT;
  f.latched = true;
  auto out = RoundTrip(f);
  EXPECT_EQ(out.code, ecs_lcm::fault_t::FAULT_FORCE_LIMIT);
  EXPECT_TRUE(out.latched);
}

TEST(LcmTypes, DecodeRejectsTruncatedBuffer) {
  ecs_lcm::ee_target_t m{};
  std::vector<uint8_t> buf(m.getEncodedSize());
  m.encode(buf.data(), 0, static_cast<int>(buf.size()));
  ecs_lcm::ee_target_t out;
  EXPECT_LT(out.decode(buf.data(), 0, static_cast<int>(buf.size()) - 1), 0);
}

TEST(Channels, NamesArePrefixed) {
  for (const std::string name : {ecs_bridge::channels::kRobotState, ecs_bridge::channels::kEeTarget,
                                 ecs_bridge::channels::kBridgeRequest, ecs_bridge::channels::kWrenchRaw,
                                 ecs_bridge::channels::kHeartbeat, ecs_bridge::channels::kFault}) {
    EXPECT_EQ(name.rfind("ECS_", 0), 0u) << name;
  }
}

}  // namespace
