#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cstdio>
#include <fstream>
#include <string>

#include "ecs_bridge/auth.hpp"
#include "ecs_bridge/config.hpp"
#include "ecs_lcm/bridge_request_t.hpp"
#include "ecs_lcm/ee_target_t.hpp"

namespace ecs_bridge {
namespace {

std::string Hex(const std::vector<uint8_t>& bytes) {
  std::string out;
  char buf[3];
  for (auto b : bytes) {
    std::snprintf(buf, sizeof(buf), "%02x", b);
    out += buf;
  }
  return out;
}

TEST(Hmac, MatchesRfc4231TestCase2) {
  const std::string key = "Jefe", data = "what do ya want for nothing?";
  const auto mac = Hmac(std::vector<uint8_t>(key.begin(), key.end()), reinterpret_cast<const uint8_t*>(data.data()),
                        data.size());
  EXPECT_EQ(Hex(mac), "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843");
}

TEST(Mac, ASignedMessageVerifiesAndAnyChangeOrOtherKeyDoesNot) {
  const std::vector<uint8_t> key(32, 1), other(32, 2);
  ecs_lcm::ee_target_t t{};
  t.session_id = 7;
  t.seq = 3;
  t.quaternion_wxyz[0] = 1.0;
  SignMac(t, key);
  EXPECT_TRUE(VerifyMac(t, key));
  EXPECT_FALSE(VerifyMac(t, other));
  auto moved = t;
  moved.position_m[0] += 1e-3;
  EXPECT_FALSE(VerifyMac(moved, key));
  auto later = t;
  later.seq = INT64_MAX;
  EXPECT_FALSE(VerifyMac(later, key));
  ecs_lcm::bridge_request_t r{};
  r.session_id = 7;
  r.request = ecs_lcm::bridge_request_t::REQUEST_ARM;
  r.reason = "test";
  EXPECT_FALSE(VerifyMac(r, key));  // unsigned: mac all zero
  SignMac(r, key);
  EXPECT_TRUE(VerifyMac(r, key));
}

std::string WriteFile(const std::string& name, const std::string& text, mode_t mode) {
  const std::string path = ::testing::TempDir() + name;
  std::remove(path.c_str());
  std::ofstream(path) << text;
  ::chmod(path.c_str(), mode);
  return path;
}

TEST(KeyFile, AGoodKeyIsReadAndEveryBadOneIsNamed) {
  const std::string hex(64, 'a');
  EXPECT_EQ(ReadKeyFile(WriteFile("ecs_key_ok", hex + "\n", 0600)).size(), 32u);
  auto error = [](const std::string& path) {
    try {
      ReadKeyFile(path);
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(error("").find("required"), std::string::npos);
  EXPECT_NE(error("/nonexistent/key").find("not found"), std::string::npos);
  EXPECT_NE(error(WriteFile("ecs_key_open", hex, 0644)).find("readable by others"), std::string::npos);
  EXPECT_NE(error(WriteFile("ecs_key_short", "abcd", 0600)).find("at least 32"), std::string::npos);
  EXPECT_NE(error(WriteFile("ecs_key_text", std::string(64, 'z'), 0600)).find("not hex"), std::string::npos);
}

}  // namespace
}  // namespace ecs_bridge
