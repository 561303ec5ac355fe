// The command guard: decides whether a target pose may be executed. Pure logic, no I/O, no clocks of its own:
// every time it needs is passed in, so tests drive it with made-up times.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <string>

#include <Eigen/Core>

#include "ecs_bridge/pose.hpp"

namespace ecs_bridge {

// bridge.guard of the config (no defaults here: the config is the one home of these numbers).
struct GuardLimits {
  double max_command_age_s;  // a target older than this (since receipt, or by its stamp) is dropped
  double expire_s;  // no accepted target for this long -> hold
  double max_step_translation_m;  // |target - measured| per command
  double max_step_rotation_rad;
  Eigen::Vector3d workspace_min_m;  // EE position box, base frame
  Eigen::Vector3d workspace_max_m;
  double max_force_n;  // |F| above the tare taken at arming -> latched fault
};

// Values match ecs_lcm::robot_state_t::REJECT_* (checked by a test).
enum class Rejection : int8_t {
  kNone = 0,
  kNotArmed = 1,
  kWrongSession = 2,
  kOldSequence = 3,
  kTooOld = 4,
  kNotFinite = 5,
  kStepTooLarge = 6,
  kOutsideWorkspace = 7,
  kForceLimit = 8,
  kFaultLatched = 9,
  kBadMac = 10,  // not signed with the arm key (auth.hpp): checked by the bridge before the guard sees it
};

// Values match ecs_lcm::robot_state_t::GUARD_*.
enum class GuardState : int8_t { kDisarmed = 0, kArmed = 1, kHolding = 2, kFault = 3 };

const char* ToString(Rejection r);

struct TargetCommand {
  int64_t session_id = 0;
  int64_t seq = 0;
  int64_t sent_utime = 0;      // sender's wall clock, us since the epoch
  double max_age_s = 0.0;      // the sender's own limit; the guard uses min(this, limits.max_command_age_s)
  double receipt_steady_s = 0; // bridge's steady clock at receipt
  Pose pose;
};

struct GuardInputs {
  double now_steady_s = 0.0;
  int64_t now_wall_utime = 0;
  Pose measured;
  double force_n = 0.0;  // |F| above the tare
};

class CommandGuard {
 public:
  explicit CommandGuard(const GuardLimits& limits) : limits_(limits) {}

  // Arms for a session (> 0). Refused (returns false) while the force is over the limit, and for a session armed
  // before (one arming, one session: a replayed arm request cannot restart an ended session or reset the armed
  // one's sequence). Asking again for the armed session changes nothing.
  bool Arm(int64_t session_id, double force_n, double now_steady_s);
  // Whether session_id has been armed before (one of the last kRememberedSessions).
  bool SessionUsed(int64_t session_id) const;
  void Disarm();

  // Checks a target against every rule; on acceptance records its sequence number and time. Never throws.
  Rejection Offer(const TargetCommand& cmd, const GuardInputs& in);

  // Periodic checks, once per control tick. Returns true when the state changed (so the caller publishes once).
  // Force over the limit latches kFault (disarmed until re-armed); no accepted target for expire_s -> kHolding.
  bool Tick(const GuardInputs& in);

  // Latches a fault from outside the guard (e.g. the arm link is lost). Cleared only by Arm().
  void LatchFault();

  GuardState state() const { return state_; }
  int64_t session_id() const { return session_id_; }
  int64_t last_accepted_seq() const { return last_seq_; }
  const GuardLimits& limits() const { return limits_; }

 private:
  GuardLimits limits_;
  GuardState state_ = GuardState::kDisarmed;
  int64_t session_id_ = 0;
  int64_t last_seq_ = 0;
  double last_accept_steady_s_ = 0.0;
  static constexpr size_t kRememberedSessions = 4096;
  std::deque<int64_t> used_sessions_;
};

}  // namespace ecs_bridge
