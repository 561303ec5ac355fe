#include "ecs_bridge/netft.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace ecs_bridge::netft {
namespace {

void PutU16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v >> 8);
  p[1] = static_cast<uint8_t>(v);
}
void PutU32(uint8_t* p, uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<uint8_t>(v >> (24 - 8 * i));
}
uint32_t GetU32(const uint8_t* p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | uint32_t{p[3]};
}

}  // namespace

std::array<uint8_t, kRequestSize> EncodeRequest(uint16_t command, uint32_t sample_count) {
  std::array<uint8_t, kRequestSize> out{};
  PutU16(out.data(), kHeader);
  PutU16(out.data() + 2, command);
  PutU32(out.data() + 4, sample_count);
  return out;
}

std::array<uint8_t, kRecordSize> EncodeRecord(const Record& r) {
  std::array<uint8_t, kRecordSize> out{};
  PutU32(out.data(), r.rdt_sequence);
  PutU32(out.data() + 4, r.ft_sequence);
  PutU32(out.data() + 8, r.status);
  for (int i = 0; i < 6; ++i) PutU32(out.data() + 12 + 4 * i, static_cast<uint32_t>(r.counts[i]));
  return out;
}

std::optional<Record> DecodeRecord(const uint8_t* data, size_t size) {
  if (size != kRecordSize) return std::nullopt;
  Record r;
  r.rdt_sequence = GetU32(data);
  r.ft_sequence = GetU32(data + 4);
  r.status = GetU32(data + 8);
  for (int i = 0; i < 6; ++i) r.counts[i] = static_cast<int32_t>(GetU32(data + 12 + 4 * i));
  return r;
}

Wrench ToWrench(const Record& r, double counts_per_force, double counts_per_torque) {
  Wrench w;
  for (int i = 0; i < 3; ++i) {
    w.force_n[i] = r.counts[i] / counts_per_force;
    w.torque_nm[i] = r.counts[3 + i] / counts_per_torque;
  }
  return w;
}

int64_t LostBetween(uint32_t previous, uint32_t current) {
  const uint32_t step = current - previous;  // modulo 2^32 by unsigned arithmetic
  if (step == 0 || step > 0x80000000u) return -1;
  return static_cast<int64_t>(step) - 1;
}

Client::Client(const ClientOptions& options) : options_(options) {
  fd_ = ::socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd_ < 0) throw std::runtime_error(std::string("netft: socket: ") + std::strerror(errno));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(options_.port));
  if (::inet_pton(AF_INET, options_.host.c_str(), &addr.sin_addr) != 1) {
    ::close(fd_);
    throw std::runtime_error("netft: bad host address '" + options_.host + "'");
  }
  // connect() filters datagrams to the box's address and lets send() be used.
  if (::connect(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
    const std::string why = std::strerror(errno);
    ::close(fd_);
    throw std::runtime_error("netft: connect: " + why);
  }
}

Client::~Client() {
  if (fd_ >= 0) ::close(fd_);
}

void Client::Send(uint16_t command, uint32_t count) {
  const auto packet = EncodeRequest(command, count);
  // A lost request is retried by the silence logic; a full socket buffer is not an error worth dying for.
  (void)::send(fd_, packet.data(), packet.size(), 0);
}

void Client::StartStreaming(double now_steady_s) {
  Send(kCmdStartRealtime, 0);
  last_start_request_s_ = now_steady_s;
  if (!started_) silence_.Heard(now_steady_s);
  started_ = true;
}

void Client::StopStreaming() { Send(kCmdStop, 0); }

void Client::SoftwareBias() { Send(kCmdSetSoftwareBias, 0); }

std::vector<Sample> Client::Poll(double now_steady_s) {
  std::vector<Sample> samples;
  uint8_t buf[256];
  while (true) {
    const ssize_t n = ::recv(fd_, buf, sizeof(buf), 0);
    if (n < 0) break;  // EAGAIN, or ECONNREFUSED while nothing listens: both mean no data now
    auto record = DecodeRecord(buf, static_cast<size_t>(n));
    if (!record) {
      ++stats_.short_packets;
      continue;
    }
    if (have_sequence_) {
      const int64_t lost = LostBetween(last_sequence_, record->rdt_sequence);
      if (lost < 0) {
        ++stats_.out_of_order;
        continue;
      }
      stats_.lost += lost;
    }
    have_sequence_ = true;
    last_sequence_ = record->rdt_sequence;
    last_status_word_ = record->status;
    if (record->status != 0) ++stats_.bad_status;
    ++stats_.received;
    samples.push_back(
        Sample{*record, ToWrench(*record, options_.counts_per_force, options_.counts_per_torque), now_steady_s});
  }
  if (!samples.empty()) {
    silence_.Heard(now_steady_s);
    status_ = samples.back().record.status == 0 ? SensorStatus::kOk : SensorStatus::kError;
  } else if (silence_.Check(now_steady_s) > options_.silence_timeout_s) {
    status_ = SensorStatus::kSilent;
    if (now_steady_s - last_start_request_s_ > options_.silence_timeout_s) {
      ++stats_.restarts;
      Send(kCmdStartRealtime, 0);
      last_start_request_s_ = now_steady_s;
    }
  }
  return samples;
}

}  // namespace ecs_bridge::netft
