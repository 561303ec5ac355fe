#include "ecs_bridge/guard.hpp"

#include <algorithm>
#include <cmath>

namespace ecs_bridge {

const char* ToString(Rejection r) {
  switch (r) {
    case Rejection::kNone: return "accepted";
    case Rejection::kNotArmed: return "bridge not armed";
    case Rejection::kWrongSession: return "session id is not the armed session";
    case Rejection::kOldSequence: return "sequence number not above the last accepted one";
    case Rejection::kTooOld: return "command older than its max age";
    case Rejection::kNotFinite: return "non-finite number or non-unit quaternion";
    case Rejection::kStepTooLarge: return "step from the current pose too large";
    case Rejection::kOutsideWorkspace: return "target outside the workspace box";
    case Rejection::kForceLimit: return "measured force over the limit";
    case Rejection::kFaultLatched: return "fault latched; re-arm to clear";
    case Rejection::kBadMac: return "not signed with the arm key";
  }
  return "unknown";
}

bool CommandGuard::Arm(int64_t session_id, double force_n, double now_steady_s) {
  if (session_id <= 0 || !(force_n < limits_.max_force_n)) return false;
  // The session already armed, asked again (a retried request): nothing changes, its sequence least of all.
  if (session_id == session_id_ && state_ != GuardState::kFault) return true;
  if (SessionUsed(session_id)) return false;
  used_sessions_.push_back(session_id);
  if (used_sessions_.size() > kRememberedSessions) used_sessions_.pop_front();
  state_ = GuardState::kArmed;
  session_id_ = session_id;
  last_seq_ = 0;
  last_accept_steady_s_ = now_steady_s;
  return true;
}

bool CommandGuard::SessionUsed(int64_t session_id) const {
  return std::find(used_sessions_.begin(), used_sessions_.end(), session_id) != used_sessions_.end();
}

void CommandGuard::Disarm() {
  if (state_ != GuardState::kFault) state_ = GuardState::kDisarmed;
  session_id_ = 0;
}

void CommandGuard::LatchFault() {
  state_ = GuardState::kFault;
  session_id_ = 0;
}

Rejection CommandGuard::Offer(const TargetCommand& cmd, const GuardInputs& in) {
  if (state_ == GuardState::kFault) return Rejection::kFaultLatched;
  if (state_ == GuardState::kDisarmed) return Rejection::kNotArmed;
  if (cmd.session_id != session_id_) return Rejection::kWrongSession;
  if (cmd.seq <= last_seq_) return Rejection::kOldSequence;
  const double norm = cmd.pose.orientation.coeffs().norm();
  if (!cmd.pose.IsFinite() || !std::isfinite(cmd.max_age_s) || std::abs(norm - 1.0) > 1e-3) {
    return Rejection::kNotFinite;
  }
  const double max_age = std::min(cmd.max_age_s, limits_.max_command_age_s);
  const double age_since_receipt = in.now_steady_s - cmd.receipt_steady_s;
  const double age_by_stamp = static_cast<double>(in.now_wall_utime - cmd.sent_utime) * 1e-6;
  // A stamp from the future is as suspect as an old one: clocks disagree, so trust neither.
  if (!(max_age > 0) || age_since_receipt > max_age || std::abs(age_by_stamp) > max_age) return Rejection::kTooOld;
  if ((cmd.pose.position_m - in.measured.position_m).norm() > limits_.max_step_translation_m ||
      RotationAngle(cmd.pose.orientation, in.measured.orientation) > limits_.max_step_rotation_rad) {
    return Rejection::kStepTooLarge;
  }
  if ((cmd.pose.position_m.array() < limits_.workspace_min_m.array()).any() ||
      (cmd.pose.position_m.array() > limits_.workspace_max_m.array()).any()) {
    return Rejection::kOutsideWorkspace;
  }
  if (!(in.force_n < limits_.max_force_n)) return Rejection::kForceLimit;
  last_seq_ = cmd.seq;
  last_accept_steady_s_ = in.now_steady_s;
  state_ = GuardState::kArmed;
  return Rejection::kNone;
}

bool CommandGuard::Tick(const GuardInputs& in) {
  if (state_ == GuardState::kFault || state_ == GuardState::kDisarmed) return false;
  if (!(in.force_n < limits_.max_force_n)) {
    LatchFault();
    return true;
  }
  if (state_ == GuardState::kArmed && in.now_steady_s - last_accept_steady_s_ > limits_.expire_s) {
    state_ = GuardState::kHolding;
    return true;
  }
  return false;
}

}  // namespace ecs_bridge
