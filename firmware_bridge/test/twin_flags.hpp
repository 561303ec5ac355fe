// The twin config's flags, as ecs-bridge hands them to the bridge (written by `make bridge`:
// ecs-bridge --print-flags > build/firmware_bridge/twin.flags), so the tests run on the config's own numbers.
#pragma once

#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "ecs_bridge/config.hpp"

namespace ecs_bridge {

inline std::vector<std::string> TwinFlags() {
  std::ifstream in(ECS_TWIN_FLAGS);
  if (!in) throw std::runtime_error(std::string(ECS_TWIN_FLAGS) + " missing: `make bridge` writes it");
  std::vector<std::string> flags;
  for (std::string line; std::getline(in, line);) {
    if (!line.empty()) flags.push_back(line);
  }
  return flags;
}

// The twin's flags with `--key=value` replacing the flag of that key (or added, for a key the twin lacks).
inline std::vector<std::string> TwinFlagsWith(const std::vector<std::string>& replacements) {
  auto flags = TwinFlags();
  for (const auto& r : replacements) {
    const std::string key = r.substr(0, r.find('=') + 1);
    bool replaced = false;
    for (auto& f : flags) {
      if (f.rfind(key, 0) == 0) f = r, replaced = true;
    }
    if (!replaced) flags.push_back(r);
  }
  return flags;
}

inline BridgeConfig TwinConfig(const std::vector<std::string>& replacements = {}) {
  return ParseBridgeFlags(TwinFlagsWith(replacements));
}

}  // namespace ecs_bridge
