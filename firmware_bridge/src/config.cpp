#include "ecs_bridge/config.hpp"

#include <openssl/sha.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include <toml++/toml.h>

namespace ecs_bridge {
namespace {

// Physical bounds every limit must keep, whatever a config or --set says: the same numbers as ecs_runtime/config.py
// (tests/test_config.py holds both loaders to them).
constexpr double kMaxContactForceN = 200.0;
constexpr double kMaxStepTranslationM = 0.05;
constexpr double kMaxStepRotationRad = 0.5;
constexpr double kPandaReachM = 0.855;
constexpr double kPandaZMinM = -0.36, kPandaZMaxM = 1.19;
constexpr double kPandaMaxSpeedMPerS = 1.7;
constexpr double kPandaMaxAngularSpeedRadPerS = 2.5;
constexpr int kMaxTareSamples = 10000;
constexpr int kMaxWrenchDecimation = 1000;

class Section {
 public:
  Section(const toml::table* table, std::string name) : table_(table), name_(std::move(name)) {
    if (!table_) throw ConfigError("missing section '" + name_ + "'");
  }
  // Call once every key has been read: any key left over is unknown.
  void Finish() const {
    for (const auto& [key, value] : *table_) {
      if (!used_.count(std::string(key.str()))) throw ConfigError("unknown key '" + Key(std::string(key.str())) + "'");
    }
  }

  const toml::node& Node(const std::string& key) {
    used_.insert(key);
    const toml::node* node = table_->get(key);
    if (!node) throw ConfigError("missing key '" + Key(key) + "'");
    return *node;
  }
  double Number(const std::string& key, bool positive = true) {
    const auto& n = Node(key);
    double v;
    if (auto i = n.value_exact<int64_t>()) v = static_cast<double>(*i);
    else if (auto d = n.value_exact<double>()) v = *d;
    else throw ConfigError("bad value for '" + Key(key) + "': expected a number");
    if (!std::isfinite(v) || (positive && !(v > 0))) {
      throw ConfigError("bad value for '" + Key(key) + "': expected a finite number" + (positive ? " > 0" : ""));
    }
    return v;
  }
  double NumberIn(const std::string& key, double low, double high) {
    const double v = Number(key);
    if (!(v >= low && v <= high)) {
      std::ostringstream why;
      why << "bad value for '" << Key(key) << "': must be within " << low << ".." << high << ", got " << v;
      throw ConfigError(why.str());
    }
    return v;
  }
  int IntegerIn(const std::string& key, int low, int high) {
    auto v = Node(key).value_exact<int64_t>();
    if (!v || *v < low || *v > high) {
      throw ConfigError("bad value for '" + Key(key) + "': expected an integer from " + std::to_string(low) + " to " +
                        std::to_string(high));
    }
    return static_cast<int>(*v);
  }
  std::string String(const std::string& key) {
    auto v = Node(key).value_exact<std::string>();
    if (!v) throw ConfigError("bad value for '" + Key(key) + "': expected a string");
    return *v;
  }
  Eigen::Vector3d InReach(const std::string& key) {
    const Eigen::Vector3d v = Vector3(key);
    if (std::abs(v.x()) > kPandaReachM || std::abs(v.y()) > kPandaReachM || v.z() < kPandaZMinM || v.z() > kPandaZMaxM) {
      throw ConfigError("bad value for '" + Key(key) + "': outside the Panda's reach");
    }
    return v;
  }
  Eigen::Vector3d Vector3(const std::string& key) {
    const auto* array = Node(key).as_array();
    if (!array || array->size() != 3) throw ConfigError("bad value for '" + Key(key) + "': expected 3 numbers");
    Eigen::Vector3d out;
    for (size_t i = 0; i < 3; ++i) {
      const auto& n = *array->get(i);
      auto x = n.value<double>();
      if (!x || !std::isfinite(*x)) throw ConfigError("bad value for '" + Key(key) + "': expected 3 finite numbers");
      out[static_cast<int>(i)] = *x;
    }
    return out;
  }
  const toml::table* Table(const std::string& key) {
    used_.insert(key);
    return table_->get_as<toml::table>(key);
  }
  std::string Key(const std::string& key) const { return name_ + "." + key; }

 private:
  const toml::table* table_;
  std::string name_;
  std::set<std::string> used_;
};

// Top's values win; tables present in both merge key by key (as ecs_runtime.config.merge).
void Merge(toml::table& base, const toml::table& top) {
  for (const auto& [key, value] : top) {
    auto* base_table = base.get_as<toml::table>(key.str());
    if (base_table && value.is_table()) {
      Merge(*base_table, *value.as_table());
    } else {
      base.insert_or_assign(key.str(), value);
    }
  }
}

// Reads a TOML file and resolves its `extends` chain (a file name relative to the file), as the Python loader does,
// so that the bridge reads hardware.toml as every other process does.
toml::table ReadToml(const std::filesystem::path& path, std::vector<std::filesystem::path> seen = {}) {
  std::error_code ec;
  const auto resolved = std::filesystem::weakly_canonical(path, ec);
  for (const auto& p : seen) {
    if (p == resolved) throw ConfigError("config " + path.string() + ": `extends` loops back to itself");
  }
  toml::table root;
  try {
    root = toml::parse_file(resolved.string());
  } catch (const toml::parse_error& e) {
    std::ostringstream why;
    why << "config " << path.string() << ": " << e.description();
    throw ConfigError(why.str());
  }
  const toml::node* base = root.get("extends");
  if (!base) return root;
  const auto base_name = base->value_exact<std::string>();
  if (!base_name) throw ConfigError("config " + path.string() + ": `extends` must be a file name");
  seen.push_back(resolved);
  toml::table merged = ReadToml(resolved.parent_path() / *base_name, seen);
  root.erase("extends");
  Merge(merged, root);
  return merged;
}

void ApplyOverride(toml::table& root, const std::string& text) {
  const auto eq = text.find('=');
  if (eq == std::string::npos || eq == 0) throw ConfigError("--set '" + text + "': expected key=value");
  const std::string key = text.substr(0, eq);
  const std::string raw = text.substr(eq + 1);
  toml::table parsed;
  try {
    parsed = toml::parse("v = " + raw);
  } catch (const toml::parse_error&) {
    parsed = toml::table{{"v", raw}};  // a bare word is a string, as in the Python loader
  }
  toml::table* node = &root;
  std::stringstream parts(key);
  std::string part, next;
  std::getline(parts, part, '.');
  while (std::getline(parts, next, '.')) {
    auto* child = node->get_as<toml::table>(part);
    if (!child) throw ConfigError("unknown key '" + key + "'");
    node = child;
    part = next;
  }
  if (!node->contains(part)) throw ConfigError("unknown key '" + key + "'");
  node->insert_or_assign(part, *parsed.get("v"));
}

}  // namespace

std::string ConfigFingerprint(const std::string& path, const std::vector<std::string>& overrides) {
  // The same keys as ecs_runtime.config.STACK_KEYS: a stack's own bus, ports, key and start rule.
  static const std::set<std::string> kStackKeys = {"lcm.url", "sim.ft.rdt_port", "bridge.netft.port",
                                                   "bridge.auth_key_file", "sim.start_held"};
  std::string data;
  std::vector<std::filesystem::path> seen;
  std::error_code ec;
  for (auto file = std::filesystem::weakly_canonical(path, ec);;) {
    if (std::find(seen.begin(), seen.end(), file) != seen.end()) break;
    seen.push_back(file);
    std::ifstream in(file, std::ios::binary);
    std::stringstream bytes;
    bytes << in.rdbuf();
    data += bytes.str();
    data.push_back('\0');
    toml::table root;
    try {
      root = toml::parse(bytes.str());
    } catch (const toml::parse_error&) {
      break;
    }
    const auto base = root["extends"].value<std::string>();
    if (!base) break;
    file = std::filesystem::weakly_canonical(file.parent_path() / *base, ec);
  }
  for (const auto& o : overrides) {
    std::string key = o.substr(0, o.find('='));
    key.erase(0, key.find_first_not_of(" \t"));
    key.erase(key.find_last_not_of(" \t") + 1);
    bool job_section = false;  // ecs_runtime.config.JOB_SECTIONS: read by a job only, not by the stack
    for (const char* prefix : {"runtime.", "calibrate.", "collect.", "dataset."}) {
      job_section = job_section || key.rfind(prefix, 0) == 0;
    }
    if (!kStackKeys.count(key) && !job_section) data += o + "\n";
  }
  unsigned char digest[SHA256_DIGEST_LENGTH];
  SHA256(reinterpret_cast<const unsigned char*>(data.data()), data.size(), digest);
  char hex[2 * SHA256_DIGEST_LENGTH + 1];
  for (int i = 0; i < SHA256_DIGEST_LENGTH; ++i) std::snprintf(hex + 2 * i, 3, "%02x", digest[i]);
  return hex;
}

BridgeConfig LoadBridgeConfig(const std::string& path, const std::vector<std::string>& overrides) {
  toml::table root = ReadToml(path);
  for (const auto& o : overrides) ApplyOverride(root, o);

  BridgeConfig c;
  {
    Section lcm(root.get_as<toml::table>("lcm"), "lcm");
    c.lcm_url = lcm.String("url");
    // [lcm] is shared with the Python processes; the bridge reads only the URL.
  }
  Section b(root.get_as<toml::table>("bridge"), "bridge");
  c.backend = b.String("backend");
  if (c.backend != "twin" && c.backend != "franka") {
    throw ConfigError("bad value for 'bridge.backend': expected \"twin\" or \"franka\"");
  }
  c.robot_ip = b.String("robot_ip");
  c.control_rate_hz = b.Number("control_rate_hz");
  c.state_rate_hz = b.Number("state_rate_hz");
  if (c.state_rate_hz < 100.0) throw ConfigError("bad value for 'bridge.state_rate_hz': must be >= 100");
  c.heartbeat_rate_hz = b.Number("heartbeat_rate_hz");
  c.twin_link_timeout_s = b.Number("twin_link_timeout_s");
  c.twin_busy_timeout_s = b.Number("twin_busy_timeout_s");
  if (!(c.twin_busy_timeout_s >= c.twin_link_timeout_s)) {
    throw ConfigError("bad value for 'bridge.twin_busy_timeout_s': must be >= bridge.twin_link_timeout_s");
  }
  c.wrench_decimation = b.IntegerIn("wrench_decimation", 1, kMaxWrenchDecimation);
  c.tare_samples = b.IntegerIn("tare_samples", 1, kMaxTareSamples);
  c.realtime_priority = b.IntegerIn("realtime_priority", 0, 99);
  c.auth_key_file = b.String("auth_key_file");
  {
    Section n(b.Table("netft"), "bridge.netft");
    c.netft.host = n.String("host");
    c.netft.port = n.IntegerIn("port", 1, 65535);
    c.netft.counts_per_force = n.Number("counts_per_force");
    c.netft.counts_per_torque = n.Number("counts_per_torque");
    c.netft.silence_timeout_s = n.Number("silence_timeout_s");
    n.Finish();
  }
  {
    Section g(b.Table("guard"), "bridge.guard");
    c.guard.max_command_age_s = g.Number("max_command_age_s");
    c.guard.expire_s = g.Number("expire_s");
    c.guard.max_step_translation_m = g.NumberIn("max_step_translation_m", 0.0, kMaxStepTranslationM);
    c.guard.max_step_rotation_rad = g.NumberIn("max_step_rotation_rad", 0.0, kMaxStepRotationRad);
    c.guard.workspace_min_m = g.InReach("workspace_min_m");
    c.guard.workspace_max_m = g.InReach("workspace_max_m");
    if ((c.guard.workspace_min_m.array() >= c.guard.workspace_max_m.array()).any()) {
      throw ConfigError("bad value for 'bridge.guard.workspace_min_m': must be below workspace_max_m");
    }
    c.guard.max_force_n = g.NumberIn("max_force_n", 0.0, kMaxContactForceN);
    g.Finish();
  }
  {
    Section m(b.Table("motion"), "bridge.motion");
    c.motion.max_speed_m_per_s = m.NumberIn("max_speed_m_per_s", 0.0, kPandaMaxSpeedMPerS);
    c.motion.max_angular_speed_rad_per_s = m.NumberIn("max_angular_speed_rad_per_s", 0.0, kPandaMaxAngularSpeedRadPerS);
    m.Finish();
  }
  {
    Section f(b.Table("franka"), "bridge.franka");
    c.franka.translational_stiffness_n_per_m = f.Number("translational_stiffness_n_per_m");
    c.franka.rotational_stiffness_nm_per_rad = f.Number("rotational_stiffness_nm_per_rad");
    c.franka.collision_torque_threshold_nm = f.Number("collision_torque_threshold_nm");
    c.franka.collision_force_threshold_n = f.Number("collision_force_threshold_n");
    c.franka.arm_link_timeout_s = f.Number("arm_link_timeout_s");
    f.Finish();
  }
  b.Finish();
  c.fingerprint = ConfigFingerprint(path, overrides);
  return c;
}

void CheckLcmUrl(const std::string& url) {
  if (url.rfind("udpm://", 0) != 0) return;
  const auto query_start = url.find('?');
  if (query_start == std::string::npos) return;
  std::string query = url.substr(query_start + 1);
  size_t pos = 0;
  while (pos <= query.size()) {
    size_t end = query.find('&', pos);
    if (end == std::string::npos) end = query.size();
    const std::string item = query.substr(pos, end - pos);
    const auto eq = item.find('=');
    if (item.substr(0, eq) == "ttl") {
      const std::string value = eq == std::string::npos ? "" : item.substr(eq + 1);
      bool zero = !value.empty();
      for (char ch : value) zero = zero && ch == '0';
      if (!zero) {
        throw ConfigError("lcm.url '" + url + "' has ttl=" + value +
                          "; ecs requires ttl=0 so traffic stays on this host");
      }
    }
    pos = end + 1;
  }
}

}  // namespace ecs_bridge
