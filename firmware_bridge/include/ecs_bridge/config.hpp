// The bridge's settings: the [lcm] and [bridge] sections of the same TOML file the Python processes read
// (ecs_runtime/configs/*.toml). Every key is required; unknown keys and wrong types are errors naming the key.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

#include "ecs_bridge/guard.hpp"
#include "ecs_bridge/interpolator.hpp"
#include "ecs_bridge/netft.hpp"

namespace ecs_bridge {

class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The Panda's impedance and reflex settings (backend "franka" only).
struct FrankaConfig {
  double translational_stiffness_n_per_m = 600.0;
  double rotational_stiffness_nm_per_rad = 30.0;
  double collision_torque_threshold_nm = 20.0;
  double collision_force_threshold_n = 20.0;
  double arm_link_timeout_s = 0.085;  // wall time without a libfranka robot state -> latched fault
};

struct BridgeConfig {
  std::string lcm_url;
  std::string backend;              // "twin" or "franka"
  std::string robot_ip;             // franka only
  double control_rate_hz = 1000.0;
  double state_rate_hz = 200.0;     // robot_state_t publish rate
  double heartbeat_rate_hz = 1.0;
  double twin_link_timeout_s = 1.0; // twin backend: wall time the twin is silent and not running -> gone
  double twin_busy_timeout_s = 30.0; // twin backend: wall time the twin is silent while running -> hung
  int wrench_decimation = 1;        // publish every Nth F/T record
  int tare_samples = 50;            // F/T records averaged into the force tare at arming
  int realtime_priority = 0;        // franka backend: SCHED_FIFO priority, 1-99; 0 keeps the default scheduler
  std::string auth_key_file;        // the key a client's targets and requests must carry an HMAC under (auth.hpp)
  std::string fingerprint;          // ConfigFingerprint of the file and overrides it was loaded from
  netft::ClientOptions netft;
  GuardLimits guard;
  MotionLimits motion;
  FrankaConfig franka;
};

// Throws ConfigError (one line, naming the key) for a missing file, bad TOML, unknown, missing or mistyped keys.
// overrides are "section.key=value" with a TOML value, applied after the file.
BridgeConfig LoadBridgeConfig(const std::string& path, const std::vector<std::string>& overrides);

// SHA-256 (hex) of what a process is configured to do, as ecs_runtime.config.config_fingerprint: every file of the
// `extends` chain (top first, each followed by a NUL), then each override but the stack's own keys, one per line.
std::string ConfigFingerprint(const std::string& path, const std::vector<std::string>& overrides);

// Throws ConfigError unless a udpm:// URL's TTL is exactly 0 (parsed from the query; absent is LCM's default, 0):
// ecs traffic must never leave this host. Other providers (memq://, file://) pass.
void CheckLcmUrl(const std::string& url);

}  // namespace ecs_bridge
