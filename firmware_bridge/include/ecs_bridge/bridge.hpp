// The bridge's one loop: targets in, guard, interpolation, setpoints out; F/T in, raw wrench out; robot state,
// heartbeat and fault events out. Backend-independent: the arm is an ArmBackend, time is passed in (twin time on
// the twin, the steady and system clocks on hardware).
#pragma once

#include <cstdint>
#include <deque>
#include <limits>
#include <map>
#include <string>

#include <lcm/lcm-cpp.hpp>

#include "ecs_bridge/arm.hpp"
#include "ecs_bridge/config.hpp"
#include "ecs_bridge/guard.hpp"
#include "ecs_bridge/interpolator.hpp"
#include "ecs_bridge/netft.hpp"
#include "ecs_bridge/silence_timer.hpp"

namespace ecs_bridge {

struct BridgeStats {
  int64_t targets_received = 0;
  int64_t targets_accepted = 0;
  int64_t targets_rejected = 0;
  int64_t malformed_messages = 0;
};

// One fault_t from firmware_bridge on ECS_FAULT, also written to stderr: the bridge's faults and its refusals to start.
void PublishFault(lcm::LCM& bus, int32_t code, int8_t severity, bool latched, const std::string& message,
                  int64_t utime);

class Bridge {
 public:
  // auth_key: what every target and request must carry an HMAC under (auth.hpp).
  Bridge(const BridgeConfig& config, lcm::LCM& bus, ArmBackend& arm, netft::Client& netft,
         std::vector<uint8_t> auth_key);

  // One control tick: call at control_rate_hz after handling pending LCM messages.
  void Tick(double now_steady_s, int64_t now_wall_utime);
  // On shutdown: stop the NetFT stream and say so.
  void Shutdown(int64_t now_wall_utime);
  // The arm link is lost (latches a fault, says why, once) or back (says so; re-arming is needed to move).
  void SetArmLinkLost(bool lost, const std::string& why, int64_t now_utime);
  bool arm_link_lost() const { return link_lost_reported_; }
  void PublishHeartbeat(int64_t now_utime);
  // The state as of the last tick again (the twin repeats a tick it is paused on).
  void RepeatState() { if (now_wall_utime_ > 0) PublishState(now_wall_utime_); }

  const CommandGuard& guard() const { return guard_; }
  const BridgeStats& stats() const { return stats_; }

 private:
  void OnTarget(const lcm::ReceiveBuffer* rbuf, const std::string& channel);
  void OnRequest(const lcm::ReceiveBuffer* rbuf, const std::string& channel);
  void PollNetFt(double now_steady_s, int64_t now_wall_utime);
  void CheckArmLink(double now_steady_s, int64_t now_wall_utime);
  void CheckArmError(int64_t now_wall_utime);
  void PublishState(int64_t now_wall_utime);
  void PublishFault(int32_t code, int8_t severity, bool latched, const std::string& message, int64_t utime);
  void HoldAtMeasured();
  // A dropped message (malformed, stale): counted; reported as a fault the first time for its kind, then at most
  // once a second with the count since, so a flood cannot flood the bus or the log.
  void ReportDropped(const std::string& kind, int32_t code, const std::string& why);
  double ForceAboveTare() const;
  GuardInputs Inputs(double now_steady_s, int64_t now_wall_utime) const;

  BridgeConfig config_;
  std::vector<uint8_t> auth_key_;
  lcm::LCM& bus_;
  ArmBackend& arm_;
  netft::Client& netft_;
  CommandGuard guard_;
  TargetInterpolator interpolator_;
  BridgeStats stats_;

  bool interpolator_ready_ = false;
  bool link_lost_reported_ = false;
  std::string reported_arm_error_;
  SilenceTimer arm_silence_{kMaxCountedCheckGapS};
  double last_arm_receipt_s_ = -1.0;
  // Not streaming yet is not a fault: "F/T streaming" is said when the first record comes, silence after that.
  netft::SensorStatus reported_ft_status_ = netft::SensorStatus::kSilent;
  int64_t reported_short_packets_ = 0;
  int64_t reported_lost_ = 0;
  double last_lost_report_s_ = -1e9;
  int8_t last_rejection_ = 0;
  int64_t num_rejected_ = 0;
  // The armed session's last rejected target (robot_state_t.last_rejected_seq): its sender's answer.
  int64_t last_rejected_session_ = 0;
  int64_t last_rejected_seq_ = 0;
  double last_rejection_report_s_ = -1e9;
  struct DropReport {
    int64_t count = 0;
    int64_t reported = 0;
    double last_report_s = -1e9;
  };
  std::map<std::string, DropReport> dropped_;
  int8_t last_reported_rejection_ = 0;
  double now_steady_s_ = 0;
  int64_t now_wall_utime_ = 0;
  int64_t last_state_period_ = std::numeric_limits<int64_t>::min();
  double last_heartbeat_s_ = -1e9;
  int64_t heartbeat_seq_ = 0;
  int64_t records_seen_ = 0;
  bool have_wrench_ = false;
  Wrench last_wrench_;
  Eigen::Vector3d tare_force_n_ = Eigen::Vector3d::Zero();
  std::deque<Eigen::Vector3d> recent_forces_;
};

}  // namespace ecs_bridge
