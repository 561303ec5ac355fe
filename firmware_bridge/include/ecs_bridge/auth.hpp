#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <lcm/lcm-cpp.hpp>

namespace ecs_bridge {

// Who may command the arm: the holder of bridge.auth_key_file's key (ecs_runtime/auth.py says why and what it does
// not stop). Every ee_target_t and bridge_request_t carries `mac`, HMAC-SHA256 of its LCM encoding with `mac` zeroed.
constexpr int kMacBytes = 32;
constexpr int kMinKeyBytes = 32;

// The key in path (hex); ConfigError naming the file when missing, readable by others, short or not hex.
std::vector<uint8_t> ReadKeyFile(const std::string& path);

// HMAC-SHA256 of data under key.
std::vector<uint8_t> Hmac(const std::vector<uint8_t>& key, const uint8_t* data, size_t size);

// Whether msg.mac is the HMAC of msg (encoded with mac zeroed) under key; constant time.
template <typename Msg>
bool VerifyMac(Msg msg, const std::vector<uint8_t>& key) {
  int8_t sent[kMacBytes];
  for (int i = 0; i < kMacBytes; ++i) {
    sent[i] = msg.mac[i];
    msg.mac[i] = 0;
  }
  std::vector<uint8_t> buf(static_cast<size_t>(msg.getEncodedSize()));
  if (msg.encode(buf.data(), 0, static_cast<int>(buf.size())) < 0) return false;
  const auto mac = Hmac(key, buf.data(), buf.size());
  uint8_t diff = 0;
  for (int i = 0; i < kMacBytes; ++i) diff |= static_cast<uint8_t>(sent[i]) ^ mac[static_cast<size_t>(i)];
  return diff == 0;
}

// Sets msg.mac (tests and tools that speak to the bridge as a client).
template <typename Msg>
void SignMac(Msg& msg, const std::vector<uint8_t>& key) {
  for (int i = 0; i < kMacBytes; ++i) msg.mac[i] = 0;
  std::vector<uint8_t> buf(static_cast<size_t>(msg.getEncodedSize()));
  msg.encode(buf.data(), 0, static_cast<int>(buf.size()));
  const auto mac = Hmac(key, buf.data(), buf.size());
  for (int i = 0; i < kMacBytes; ++i) msg.mac[i] = static_cast<int8_t>(mac[static_cast<size_t>(i)]);
}

}  // namespace ecs_bridge
