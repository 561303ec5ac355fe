#pragma once

#include <exception>

#include <lcm/lcm-cpp.hpp>

namespace ecs_bridge {

// Decodes an LCM message; false for anything malformed. lcm-gen's C++ decoders throw on some garbage (a negative
// string length is std::length_error), and one such datagram must not end the process that owns the safety limits.
template <typename Msg>
bool Decode(const lcm::ReceiveBuffer* rbuf, Msg& msg) {
  try {
    return msg.decode(rbuf->data, 0, static_cast<int>(rbuf->data_size)) >= 0;
  } catch (const std::exception&) {
    return false;
  }
}

}  // namespace ecs_bridge
