// The bridge's settings, as flags from the one config loader: `ecs-bridge` (ecs_runtime/bridge_process.py) loads and
// checks the TOML config like every ecs process, then starts this binary with [lcm] url, [bridge] and [cell.arm]
// as --section.key=value flags. The bridge parses no config file, so it cannot drift from the Python loader; it only
// checks that every flag is known, present once and of its type.
#pragma once

#include <optional>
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

// The Panda's reflex settings and link limit (backend "franka" only); its impedance is the cell's arm.
struct FrankaConfig {
  double translational_stiffness_n_per_m;  // cell.arm
  double rotational_stiffness_nm_per_rad;  // cell.arm
  double collision_torque_threshold_nm;
  double collision_force_threshold_n;
  double arm_link_timeout_s;  // wall time without a libfranka robot state -> latched fault
  bool enforce_realtime;  // libfranka RealtimeConfig::kEnforce (else kIgnore)
};

// Where the NetFT box's calibration comes from (netft_box.hpp): its configuration page, or an override.
struct NetFtBoxConfig {
  int http_port;
  double calibration_timeout_s;  // wall time the page is asked for at start
  std::optional<double> counts_per_force;   // override, counts per N; both or neither
  std::optional<double> counts_per_torque;  // counts per N*m
};

struct BridgeConfig {
  std::string lcm_url;
  std::string backend;  // "twin" or "franka"
  std::string robot_ip;  // franka only
  double control_rate_hz;
  double state_rate_hz;  // robot_state_t publish rate
  double heartbeat_rate_hz;
  double twin_link_timeout_s;  // twin backend: wall time the twin is silent and not running -> gone
  double twin_busy_timeout_s;  // twin backend: wall time the twin is silent while running -> hung
  int wrench_decimation;  // publish every Nth F/T record
  int tare_samples;  // F/T records averaged into the force tare at arming
  int realtime_priority;  // franka backend: SCHED_FIFO priority, 1-99; 0 keeps the default scheduler
  std::string auth_key_file;  // the key a client's targets and requests must carry an HMAC under (auth.hpp)
  std::string fingerprint;  // ecs_runtime.config.config_fingerprint of the file and overrides it was loaded from
  netft::ClientOptions netft;  // its counts_per_* are NaN until the box's calibration is resolved at start
  NetFtBoxConfig netft_box;
  GuardLimits guard;
  MotionLimits motion;
  FrankaConfig franka;
};

// args are "--section.key=value" (the config's key paths). Throws ConfigError (one line, naming the flag) for an
// unknown, repeated, missing or mistyped flag.
BridgeConfig ParseBridgeFlags(const std::vector<std::string>& args);

}  // namespace ecs_bridge
