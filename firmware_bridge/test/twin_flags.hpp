// The twin config's flags, as ecs-bridge hands them to the bridge (written by `make bridge`:
// ecs-bridge --print-flags > build/firmware_bridge/twin.flags), so the tests run on the config's own numbers.
#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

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

// A UDP socket on 127.0.0.1 that this test process holds (bound, never read) for its whole life, and its port.
struct HeldPort {
  int fd = -1;
  int port = 0;
};

inline const HeldPort& HeldLoopbackPort() {
  static const HeldPort held = [] {
    HeldPort h;
    h.fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof(addr);
    if (h.fd < 0 || ::bind(h.fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 ||
        ::getsockname(h.fd, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
      throw std::runtime_error("cannot bind a UDP port on 127.0.0.1 for the test");
    }
    h.port = ntohs(addr.sin_port);
    return h;
  }();
  return held;
}

// The twin's flags for a Bridge made inside a test: an in-process bus, and a NetFT box address that no box serves
// (the port HeldLoopbackPort holds). A Bridge sends its box start and stop requests as it runs and ends; at the
// twin's own port they reached whatever stack ran on this host and stopped its F/T stream ("F/T silent" in a run
// beside `make ctest`).
inline BridgeConfig InProcessTwinConfig(std::vector<std::string> replacements = {}) {
  const std::string port = std::to_string(HeldLoopbackPort().port);
  replacements.insert(replacements.begin(),
                      {"--lcm.url=memq://", "--bridge.netft.port=" + port, "--bridge.netft.http_port=" + port});
  return TwinConfig(replacements);
}

}  // namespace ecs_bridge
