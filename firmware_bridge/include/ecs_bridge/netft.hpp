// ATI NetFT Raw Data Transfer (RDT) over UDP: the codec (pure) and a non-blocking client.
//
// Request, 8 bytes big-endian: uint16 header 0x1234, uint16 command, uint32 sample count (0 = until stopped).
// Record, 36 bytes big-endian: uint32 rdt_sequence, uint32 ft_sequence, uint32 status, int32 Fx Fy Fz Tx Ty Tz.
// Force = counts / counts_per_force; torque = counts / counts_per_torque. The real box reports both scales on its
// web page (netftapi2.xml); they come from config here, never hard-coded.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "ecs_bridge/pose.hpp"
#include "ecs_bridge/silence_timer.hpp"

namespace ecs_bridge::netft {

inline constexpr uint16_t kHeader = 0x1234;
inline constexpr uint16_t kCmdStop = 0x0000;
inline constexpr uint16_t kCmdStartRealtime = 0x0002;
inline constexpr uint16_t kCmdSetSoftwareBias = 0x0042;
inline constexpr size_t kRequestSize = 8;
inline constexpr size_t kRecordSize = 36;

struct Record {
  uint32_t rdt_sequence = 0;
  uint32_t ft_sequence = 0;
  uint32_t status = 0;
  std::array<int32_t, 6> counts{};
};

std::array<uint8_t, kRequestSize> EncodeRequest(uint16_t command, uint32_t sample_count);
std::array<uint8_t, kRecordSize> EncodeRecord(const Record& record);
// nullopt unless exactly kRecordSize bytes.
std::optional<Record> DecodeRecord(const uint8_t* data, size_t size);
Wrench ToWrench(const Record& record, double counts_per_force, double counts_per_torque);

// Records lost between two sequence numbers, modulo 2^32: 0 for consecutive ones. Returns -1 for a repeated or
// older number (a duplicate or reordered datagram), so wrap-around from 0xFFFFFFFF to 0 is not a loss.
int64_t LostBetween(uint32_t previous, uint32_t current);

struct ClientOptions {  // bridge.netft of the config
  std::string host;
  int port;
  double counts_per_force;
  double counts_per_torque;
  double silence_timeout_s;  // no record for this long -> SILENT, and streaming is requested again
};

enum class SensorStatus : int8_t { kOk = 0, kError = 1, kSilent = 2 };  // = ecs_lcm::wrench_t::SENSOR_*

struct Sample {
  Record record;
  Wrench wrench;
  double receipt_steady_s = 0;
};

struct ClientStats {
  int64_t received = 0;
  int64_t lost = 0;          // wrap-around-safe gaps in rdt_sequence
  int64_t out_of_order = 0;  // repeated or older sequence numbers (dropped)
  int64_t short_packets = 0; // datagrams that are not 36 bytes (dropped)
  int64_t bad_status = 0;    // records with a non-zero status word (kept, flagged)
  int64_t restarts = 0;      // start requests re-sent after silence
};

// Throws std::runtime_error if the socket cannot be created.
class Client {
 public:
  explicit Client(const ClientOptions& options);
  ~Client();
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;

  void StartStreaming(double now_steady_s);
  void StopStreaming();
  void SoftwareBias();
  // Reads every pending datagram and returns the valid records in arrival order (often none or one; more when
  // the caller was late). Re-requests streaming after silence. Never blocks.
  std::vector<Sample> Poll(double now_steady_s);

  int fd() const { return fd_; }
  SensorStatus status() const { return status_; }
  uint32_t last_status_word() const { return last_status_word_; }
  const ClientStats& stats() const { return stats_; }
  const ClientOptions& options() const { return options_; }

 private:
  void Send(uint16_t command, uint32_t count);

  ClientOptions options_;
  int fd_ = -1;
  bool have_sequence_ = false;
  uint32_t last_sequence_ = 0;
  uint32_t last_status_word_ = 0;
  SilenceTimer silence_{kMaxCountedCheckGapS};
  bool started_ = false;
  double last_start_request_s_ = 0;
  SensorStatus status_ = SensorStatus::kSilent;
  ClientStats stats_;
};

}  // namespace ecs_bridge::netft
