#include "ecs_bridge/config.hpp"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <map>
#include <sstream>

namespace ecs_bridge {
namespace {

class Flags {
 public:
  explicit Flags(const std::vector<std::string>& args) {
    for (const auto& arg : args) {
      const auto eq = arg.find('=');
      if (arg.rfind("--", 0) != 0 || eq == std::string::npos || eq == 2) {
        throw ConfigError("bad argument '" + arg + "': expected --section.key=value");
      }
      const std::string key = arg.substr(2, eq - 2);
      if (!values_.emplace(key, arg.substr(eq + 1)).second) throw ConfigError("--" + key + " given twice");
    }
  }
  // Call once every flag has been read: any flag left over is unknown.
  void Finish() const {
    for (const auto& [key, value] : values_) {
      if (!used_.count(key)) throw ConfigError("unknown flag --" + key);
    }
  }

  std::string String(const std::string& key) {
    const auto it = values_.find(key);
    if (it == values_.end()) throw ConfigError("missing flag --" + key);
    used_[key] = true;
    return it->second;
  }
  double Number(const std::string& key) { return ParseNumber(key, String(key)); }
  std::optional<double> OptionalNumber(const std::string& key) {
    if (!values_.count(key)) return std::nullopt;
    return Number(key);
  }
  int Integer(const std::string& key) {
    const std::string text = String(key);
    errno = 0;
    char* end = nullptr;
    const long v = std::strtol(text.c_str(), &end, 10);
    if (text.empty() || *end != '\0' || errno == ERANGE || v < INT32_MIN || v > INT32_MAX) {
      throw ConfigError("bad value for --" + key + ": '" + text + "', expected an integer");
    }
    return static_cast<int>(v);
  }
  Eigen::Vector3d Vector3(const std::string& key) {
    std::stringstream parts(String(key));
    std::string part;
    std::vector<double> v;
    while (std::getline(parts, part, ',')) v.push_back(ParseNumber(key, part));
    if (v.size() != 3) throw ConfigError("bad value for --" + key + ": expected 3 comma-separated numbers");
    return {v[0], v[1], v[2]};
  }

 private:
  static double ParseNumber(const std::string& key, const std::string& text) {
    errno = 0;
    char* end = nullptr;
    const double v = std::strtod(text.c_str(), &end);
    if (text.empty() || *end != '\0' || errno == ERANGE || !std::isfinite(v)) {
      throw ConfigError("bad value for --" + key + ": '" + text + "', expected a finite number");
    }
    return v;
  }

  std::map<std::string, std::string> values_;
  std::map<std::string, bool> used_;
};

}  // namespace

BridgeConfig ParseBridgeFlags(const std::vector<std::string>& args) {
  Flags f(args);
  BridgeConfig c;
  c.lcm_url = f.String("lcm.url");
  c.fingerprint = f.String("fingerprint");
  c.backend = f.String("bridge.backend");
  if (c.backend != "twin" && c.backend != "franka") {
    throw ConfigError("bad value for --bridge.backend: expected twin or franka");
  }
  c.robot_ip = f.String("bridge.robot_ip");
  c.control_rate_hz = f.Number("bridge.control_rate_hz");
  c.state_rate_hz = f.Number("bridge.state_rate_hz");
  c.heartbeat_rate_hz = f.Number("bridge.heartbeat_rate_hz");
  c.twin_link_timeout_s = f.Number("bridge.twin_link_timeout_s");
  c.twin_busy_timeout_s = f.Number("bridge.twin_busy_timeout_s");
  c.wrench_decimation = f.Integer("bridge.wrench_decimation");
  c.tare_samples = f.Integer("bridge.tare_samples");
  c.realtime_priority = f.Integer("bridge.realtime_priority");
  c.auth_key_file = f.String("bridge.auth_key_file");
  c.netft.host = f.String("bridge.netft.host");
  c.netft.port = f.Integer("bridge.netft.port");
  c.netft.counts_per_force = c.netft.counts_per_torque = std::numeric_limits<double>::quiet_NaN();
  c.netft.silence_timeout_s = f.Number("bridge.netft.silence_timeout_s");
  c.netft_box.http_port = f.Integer("bridge.netft.http_port");
  c.netft_box.calibration_timeout_s = f.Number("bridge.netft.calibration_timeout_s");
  c.netft_box.counts_per_force = f.OptionalNumber("bridge.netft.counts_per_force");
  c.netft_box.counts_per_torque = f.OptionalNumber("bridge.netft.counts_per_torque");
  if (c.netft_box.counts_per_force.has_value() != c.netft_box.counts_per_torque.has_value()) {
    throw ConfigError("--bridge.netft.counts_per_force and --bridge.netft.counts_per_torque: both or neither");
  }
  c.guard.max_command_age_s = f.Number("bridge.guard.max_command_age_s");
  c.guard.expire_s = f.Number("bridge.guard.expire_s");
  c.guard.max_step_translation_m = f.Number("bridge.guard.max_step_translation_m");
  c.guard.max_step_rotation_rad = f.Number("bridge.guard.max_step_rotation_rad");
  c.guard.workspace_min_m = f.Vector3("bridge.guard.workspace_min_m");
  c.guard.workspace_max_m = f.Vector3("bridge.guard.workspace_max_m");
  c.guard.max_force_n = f.Number("bridge.guard.max_force_n");
  c.motion.max_speed_m_per_s = f.Number("bridge.motion.max_speed_m_per_s");
  c.motion.max_angular_speed_rad_per_s = f.Number("bridge.motion.max_angular_speed_rad_per_s");
  c.franka.translational_stiffness_n_per_m = f.Number("cell.arm.translational_stiffness_n_per_m");
  c.franka.rotational_stiffness_nm_per_rad = f.Number("cell.arm.rotational_stiffness_nm_per_rad");
  c.franka.collision_torque_threshold_nm = f.Number("bridge.franka.collision_torque_threshold_nm");
  c.franka.collision_force_threshold_n = f.Number("bridge.franka.collision_force_threshold_n");
  c.franka.arm_link_timeout_s = f.Number("bridge.franka.arm_link_timeout_s");
  const std::string realtime = f.String("bridge.franka.realtime_config");
  if (realtime != "enforce" && realtime != "ignore") {
    throw ConfigError("bad value for --bridge.franka.realtime_config: expected enforce or ignore");
  }
  c.franka.enforce_realtime = realtime == "enforce";
  f.Finish();
  return c;
}

}  // namespace ecs_bridge
