#include "ecs_bridge/bridge.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>

#include "ecs_bridge/channels.hpp"
#include "ecs_bridge/auth.hpp"
#include "ecs_bridge/decode.hpp"
#include "ecs_lcm/bridge_request_t.hpp"
#include "ecs_lcm/ee_target_t.hpp"
#include "ecs_lcm/fault_t.hpp"
#include "ecs_lcm/heartbeat_t.hpp"
#include "ecs_lcm/robot_state_t.hpp"
#include "ecs_lcm/wrench_t.hpp"

namespace ecs_bridge {

using ecs_lcm::fault_t;

Bridge::Bridge(const BridgeConfig& config, lcm::LCM& bus, ArmBackend& arm, netft::Client& netft,
               std::vector<uint8_t> auth_key)
    : config_(config), auth_key_(std::move(auth_key)), bus_(bus), arm_(arm), netft_(netft), guard_(config.guard),
      interpolator_(config.motion) {
  bus_.subscribe(channels::kEeTarget, &Bridge::OnTarget, this);
  bus_.subscribe(channels::kBridgeRequest, &Bridge::OnRequest, this);
}

double Bridge::ForceAboveTare() const {
  // Without a live, healthy F/T the force is unknown, and unknown counts as too high.
  if (!have_wrench_ || netft_.status() != netft::SensorStatus::kOk) return std::numeric_limits<double>::infinity();
  return (last_wrench_.force_n - tare_force_n_).norm();
}

GuardInputs Bridge::Inputs(double now_steady_s, int64_t now_wall_utime) const {
  GuardInputs in;
  in.now_steady_s = now_steady_s;
  in.now_wall_utime = now_wall_utime;
  in.measured = arm_.state().pose;
  in.force_n = ForceAboveTare();
  return in;
}

void Bridge::OnTarget(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
  const double receipt = now_steady_s_;
  ecs_lcm::ee_target_t msg{};
  if (!Decode(rbuf, msg)) {
    ++stats_.malformed_messages;
    ReportDropped("malformed " + channel, fault_t::FAULT_BAD_MESSAGE, "malformed message on " + channel);
    return;
  }
  ++stats_.targets_received;
  if (!VerifyMac(msg, auth_key_)) {
    // Before the guard: an unsigned target must not even advance the session's sequence.
    ++stats_.targets_rejected;
    ++num_rejected_;
    last_rejection_ = static_cast<int8_t>(Rejection::kBadMac);
    ReportDropped("unsigned target", fault_t::FAULT_COMMAND_REJECTED,
                  "target seq " + std::to_string(msg.seq) + " rejected: " + ToString(Rejection::kBadMac));
    return;
  }
  TargetCommand cmd;
  cmd.session_id = msg.session_id;
  cmd.seq = msg.seq;
  cmd.sent_utime = msg.utime;
  cmd.max_age_s = msg.max_age_s;
  cmd.receipt_steady_s = receipt;
  cmd.pose.position_m = Eigen::Vector3d(msg.position_m[0], msg.position_m[1], msg.position_m[2]);
  cmd.pose.orientation = QuaternionFromWxyz(msg.quaternion_wxyz);
  Rejection r = arm_.state().valid && interpolator_ready_ ? guard_.Offer(cmd, Inputs(now_steady_s_, now_wall_utime_))
                                                            : Rejection::kNotArmed;
  if (r == Rejection::kNone) {
    cmd.pose.orientation.normalize();
    interpolator_.SetTarget(cmd.pose);
    ++stats_.targets_accepted;
    return;
  }
  ++stats_.targets_rejected;
  ++num_rejected_;
  last_rejection_ = static_cast<int8_t>(r);
  if (msg.session_id == guard_.session_id()) {
    last_rejected_session_ = msg.session_id;
    last_rejected_seq_ = msg.seq;
  }
  // One fault event per change of reason, and at most one a second: a sender stuck on bad targets cannot flood.
  if (last_rejection_ != last_reported_rejection_ || now_steady_s_ - last_rejection_report_s_ > 1.0) {
    std::ostringstream why;
    why << "target seq " << msg.seq << " rejected: " << ToString(r);
    PublishFault(fault_t::FAULT_COMMAND_REJECTED, fault_t::SEVERITY_WARNING, false, why.str(), now_wall_utime_);
    last_reported_rejection_ = last_rejection_;
    last_rejection_report_s_ = now_steady_s_;
  }
}

void Bridge::OnRequest(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
  ecs_lcm::bridge_request_t msg{};
  if (!Decode(rbuf, msg)) {
    ++stats_.malformed_messages;
    ReportDropped("malformed " + channel, fault_t::FAULT_BAD_MESSAGE, "malformed message on " + channel);
    return;
  }
  if (!VerifyMac(msg, auth_key_)) {
    ReportDropped("unsigned request", fault_t::FAULT_COMMAND_REJECTED,
                  "bridge request ignored: not signed with the arm key");
    return;
  }
  // A replayed or delayed request must not arm anything.
  const double age_s = static_cast<double>(now_wall_utime_ - msg.utime) * 1e-6;
  if (!(std::abs(age_s) <= config_.guard.max_command_age_s)) {
    ReportDropped("stale request", fault_t::FAULT_COMMAND_REJECTED,
                  "bridge request ignored: stamped " + std::to_string(age_s) + " s from now");
    return;
  }
  if (msg.request == ecs_lcm::bridge_request_t::REQUEST_ARM) {
    const bool link_ok = arm_.state().valid && !link_lost_reported_;
    const bool arm_ok = arm_.state().error.empty();  // a reflex is cleared by REQUEST_RECOVER first
    // Tare: the mean of the recent raw forces; the guard limits the force above it.
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (const auto& f : recent_forces_) sum += f;
    const bool ft_ok = have_wrench_ && netft_.status() == netft::SensorStatus::kOk && !recent_forces_.empty();
    if (ft_ok) tare_force_n_ = sum / static_cast<double>(recent_forces_.size());
    const double force = ft_ok ? ForceAboveTare() : std::numeric_limits<double>::infinity();
    if (link_ok && arm_ok && ft_ok && guard_.Arm(msg.session_id, force, now_steady_s_)) {
      HoldAtMeasured();
      PublishFault(fault_t::FAULT_CLEARED, fault_t::SEVERITY_INFO, false,
                   "armed for session " + std::to_string(msg.session_id) + " (" + msg.reason + ")", now_wall_utime_);
    } else {
      PublishFault(fault_t::FAULT_COMMAND_REJECTED, fault_t::SEVERITY_WARNING, false,
                   std::string("arm refused: ") +
                       (!link_ok ? "no arm link" : !arm_ok ? "the arm is in error (" + arm_.state().error + ")" :
                        !ft_ok ? "F/T not live" :
                        msg.session_id <= 0 ? "session id must be > 0" :
                        guard_.SessionUsed(msg.session_id) && msg.session_id != guard_.session_id()
                            ? "session " + std::to_string(msg.session_id) + " was armed before (a replayed request?)"
                            : "force over limit"),
                   now_wall_utime_);
    }
  } else if (msg.request == ecs_lcm::bridge_request_t::REQUEST_DISARM) {
    guard_.Disarm();
    HoldAtMeasured();
  } else if (msg.request == ecs_lcm::bridge_request_t::REQUEST_RECOVER) {
    arm_.Recover();
  } else {
    ++stats_.malformed_messages;
  }
}

void Bridge::ReportDropped(const std::string& kind, int32_t code, const std::string& why) {
  DropReport& r = dropped_[kind];
  ++r.count;
  if (r.reported > 0 && now_steady_s_ - r.last_report_s < 1.0) return;
  const int64_t since = r.count - r.reported;
  r.reported = r.count;
  r.last_report_s = now_steady_s_;
  PublishFault(code, fault_t::SEVERITY_WARNING, false,
               why + " (" + std::to_string(since) + " dropped since the last report, " + std::to_string(r.count) +
                   " in all)",
               now_wall_utime_);
}

void Bridge::HoldAtMeasured() {
  // The setpoint moves (at the rate limit) to where the arm is, so the impedance spring lets go of any contact.
  if (arm_.state().valid) interpolator_.SetTarget(arm_.state().pose);
}

void Bridge::PollNetFt(double now_steady_s, int64_t now_wall_utime) {
  const auto samples = netft_.Poll(now_steady_s);
  const auto& st = netft_.stats();
  for (const auto& sample : samples) {
    have_wrench_ = true;
    last_wrench_ = sample.wrench;
    recent_forces_.push_back(sample.wrench.force_n);
    while (static_cast<int>(recent_forces_.size()) > config_.tare_samples) recent_forces_.pop_front();
    if (++records_seen_ % config_.wrench_decimation != 0) continue;
    ecs_lcm::wrench_t msg{};
    msg.utime = now_wall_utime;
    msg.kind = ecs_lcm::wrench_t::KIND_RAW;
    msg.frame = "ft_sensor";
    for (int i = 0; i < 3; ++i) {
      msg.force_n[i] = sample.wrench.force_n[i];
      msg.torque_nm[i] = sample.wrench.torque_nm[i];
    }
    msg.rdt_sequence = sample.record.rdt_sequence;
    msg.ft_sequence = sample.record.ft_sequence;
    msg.status_word = sample.record.status;
    msg.num_lost = st.lost;
    msg.sensor_status = static_cast<int8_t>(sample.record.status == 0 ? netft::SensorStatus::kOk
                                                                       : netft::SensorStatus::kError);
    bus_.publish(channels::kWrenchRaw, &msg);
  }
  if (netft_.status() != reported_ft_status_) {
    if (netft_.status() == netft::SensorStatus::kSilent) {
      PublishFault(fault_t::FAULT_FT_SILENT, fault_t::SEVERITY_ERROR, false, "F/T silent; re-requesting streaming",
                   now_wall_utime);
    } else if (netft_.status() == netft::SensorStatus::kError) {
      char why[96];
      std::snprintf(why, sizeof(why), "F/T status word 0x%08x", netft_.last_status_word());
      PublishFault(fault_t::FAULT_FT_STATUS, fault_t::SEVERITY_ERROR, false, why, now_wall_utime);
    } else {
      PublishFault(fault_t::FAULT_CLEARED, fault_t::SEVERITY_INFO, false, "F/T streaming", now_wall_utime);
    }
    reported_ft_status_ = netft_.status();
  }
  if (st.short_packets != reported_short_packets_) {
    PublishFault(fault_t::FAULT_BAD_MESSAGE, fault_t::SEVERITY_WARNING, false,
                 "F/T: " + std::to_string(st.short_packets) + " malformed RDT packets so far", now_wall_utime);
    reported_short_packets_ = st.short_packets;
  }
  if (st.lost != reported_lost_ && now_steady_s - last_lost_report_s_ > 1.0) {
    PublishFault(fault_t::FAULT_FT_STATUS, fault_t::SEVERITY_WARNING, false,
                 "F/T: " + std::to_string(st.lost) + " RDT records lost so far", now_wall_utime);
    reported_lost_ = st.lost;
    last_lost_report_s_ = now_steady_s;
  }
}

void Bridge::CheckArmLink(double now_steady_s, int64_t now_utime) {
  const auto& s = arm_.state();
  if (!s.valid) return;
  if (!interpolator_ready_) {
    interpolator_.Reset(s.pose);
    interpolator_ready_ = true;
  }
  // The twin's link is lockstep: each state is a tick, so it cannot be late in twin time. Whether the twin is gone is
  // judged in wall time by the twin loop (SetArmLinkLost). libfranka's states come on the wall clock.
  if (config_.backend != "franka") return;
  if (s.receipt_steady_s != last_arm_receipt_s_) {
    arm_silence_.Heard(now_steady_s);
    last_arm_receipt_s_ = s.receipt_steady_s;
  }
  if (arm_silence_.Check(now_steady_s) > config_.franka.arm_link_timeout_s) {
    char why[96];
    std::snprintf(why, sizeof(why), "no arm state for %.0f ms", arm_silence_.silent_s() * 1e3);
    SetArmLinkLost(true, why, now_utime);
  } else {
    SetArmLinkLost(false, "", now_utime);
  }
}

void Bridge::CheckArmError(int64_t now_utime) {
  const std::string& error = arm_.state().error;
  if (error == reported_arm_error_) return;
  if (!error.empty()) {
    // The arm stopped itself (a reflex): nothing moves until an operator's REQUEST_RECOVER and a new arming.
    guard_.LatchFault();
    PublishFault(fault_t::FAULT_ARM_REFLEX, fault_t::SEVERITY_ERROR, true,
                 "the arm stopped: " + error + "; send REQUEST_RECOVER, then re-arm", now_utime);
  } else {
    if (arm_.state().valid) interpolator_.Reset(arm_.state().pose);  // start again from where the arm is
    PublishFault(fault_t::FAULT_CLEARED, fault_t::SEVERITY_INFO, false,
                 "the arm recovered from: " + reported_arm_error_ + "; re-arm to move", now_utime);
  }
  reported_arm_error_ = error;
}

void Bridge::SetArmLinkLost(bool lost, const std::string& why, int64_t now_utime) {
  if (lost && !link_lost_reported_) {
    guard_.LatchFault();
    link_lost_reported_ = true;
    PublishFault(fault_t::FAULT_ARM_LINK_LOST, fault_t::SEVERITY_ERROR, true, why, now_utime);
  } else if (!lost && link_lost_reported_) {
    // The arm may have moved while we could not see it: restart the setpoint from where it is.
    if (arm_.state().valid) interpolator_.Reset(arm_.state().pose);
    link_lost_reported_ = false;
    PublishFault(fault_t::FAULT_CLEARED, fault_t::SEVERITY_INFO, false, "arm link back; re-arm to move", now_utime);
  }
}

void Bridge::Tick(double now_steady_s, int64_t now_wall_utime) {
  const double dt = now_steady_s_ > 0 ? now_steady_s - now_steady_s_ : 1.0 / config_.control_rate_hz;
  now_steady_s_ = now_steady_s;
  now_wall_utime_ = now_wall_utime;
  PollNetFt(now_steady_s, now_wall_utime);
  CheckArmLink(now_steady_s, now_wall_utime);
  CheckArmError(now_wall_utime);

  const GuardState before = guard_.state();
  if (guard_.Tick(Inputs(now_steady_s, now_wall_utime))) {
    if (guard_.state() == GuardState::kFault && before != GuardState::kFault) {
      HoldAtMeasured();
      std::ostringstream why;
      const double force = ForceAboveTare();
      if (std::isfinite(force)) {
        why << "force " << force << " N above tare >= max_force_n " << config_.guard.max_force_n << " N";
      } else {
        why << "no F/T reading (sensor " << (netft_.status() == netft::SensorStatus::kError ? "in error" : "silent")
            << "): an unknown force counts as over max_force_n";
      }
      why << "; holding at the measured pose until re-armed";
      PublishFault(fault_t::FAULT_FORCE_LIMIT, fault_t::SEVERITY_ERROR, true, why.str(), now_wall_utime);
    } else if (guard_.state() == GuardState::kHolding) {
      interpolator_.SetTarget(interpolator_.setpoint());
      PublishFault(fault_t::FAULT_COMMAND_EXPIRED, fault_t::SEVERITY_WARNING, false,
                   "no target for expire_s; holding", now_wall_utime);
    }
  }
  const bool send = interpolator_ready_ && !link_lost_reported_;
  Pose setpoint;
  if (send) setpoint = interpolator_.Step(std::max(0.0, std::min(dt, 0.01)));
  // One state in each period of the clock, counted from its zero, not "a period since the last one": ticks come a
  // little late, and that must not lower the rate. On the twin the periods are the instants ecs-sim publishes its
  // clock on, so a job holding the clock reads the state of that very instant; a sum of periods in floating point
  // drifted a tick off them, and the job read a state a period old or the paused tick's repeat, as wall time decided.
  // (The 1e-6 of a period: tick * 1 ms * rate lands a rounding error below a whole period.)
  const auto state_period = static_cast<int64_t>(std::floor(now_steady_s * config_.state_rate_hz + 1e-6));
  if (state_period != last_state_period_) {
    PublishState(now_wall_utime);
    last_state_period_ = state_period;
  }
  if (now_steady_s - last_heartbeat_s_ >= 1.0 / config_.heartbeat_rate_hz) {
    PublishHeartbeat(now_wall_utime);
    last_heartbeat_s_ = now_steady_s;
  }
  // The setpoint last: on the twin it is the answer that lets time go on, so everything this tick published must
  // be out before it (the twin's clock follows the answer, and a holder of the clock relies on that order).
  if (send) arm_.SendSetpoint(setpoint, now_wall_utime);
}

void Bridge::PublishState(int64_t now_wall_utime) {
  const auto& s = arm_.state();
  ecs_lcm::robot_state_t msg{};
  msg.utime = now_wall_utime;
  msg.session_id = guard_.session_id();
  msg.last_accepted_seq = guard_.last_accepted_seq();
  for (int i = 0; i < 3; ++i) {
    msg.ee_position_m[i] = s.pose.position_m[i];
    msg.target_position_m[i] = interpolator_.target().position_m[i];
    msg.setpoint_position_m[i] = interpolator_.setpoint().position_m[i];
  }
  QuaternionToWxyz(s.pose.orientation, msg.ee_quaternion_wxyz);
  QuaternionToWxyz(interpolator_.target().orientation, msg.target_quaternion_wxyz);
  QuaternionToWxyz(interpolator_.setpoint().orientation, msg.setpoint_quaternion_wxyz);
  for (int i = 0; i < 6; ++i) msg.ee_twist[i] = s.twist[i];
  msg.setpoint_at_target = interpolator_.AtTarget();
  msg.robot_mode = s.valid ? s.robot_mode : ecs_lcm::robot_state_t::MODE_OTHER;
  msg.command_success_rate = s.command_success_rate;
  msg.guard_state = static_cast<int8_t>(guard_.state());
  msg.last_rejection = last_rejection_;
  msg.num_rejected = num_rejected_;
  msg.last_rejected_seq = last_rejected_session_ == guard_.session_id() ? last_rejected_seq_ : 0;
  bus_.publish(channels::kRobotState, &msg);
}

void Bridge::PublishHeartbeat(int64_t now_wall_utime) {
  ecs_lcm::heartbeat_t msg{};
  msg.utime = now_wall_utime;
  msg.process = "firmware_bridge";
  msg.pid = ::getpid();
  msg.seq = ++heartbeat_seq_;
  const bool degraded = link_lost_reported_ || netft_.status() != netft::SensorStatus::kOk || !arm_.state().valid;
  msg.state = guard_.state() == GuardState::kFault ? ecs_lcm::heartbeat_t::STATE_FAULT
              : degraded                           ? ecs_lcm::heartbeat_t::STATE_DEGRADED
                                                   : ecs_lcm::heartbeat_t::STATE_RUNNING;
  const auto& st = netft_.stats();
  std::ostringstream detail;
  detail << "arm " << arm_.name() << (arm_.state().valid ? "" : " (no state yet)") << ", unusable states "
         << arm_.rejected_states() << "; F/T records "
         << st.received << ", lost " << st.lost << ", malformed " << st.short_packets << ", bad status "
         << st.bad_status << "; targets " << stats_.targets_accepted << " accepted, " << stats_.targets_rejected
         << " rejected";
  msg.detail = detail.str();
  msg.config_sha256 = config_.fingerprint;
  bus_.publish(channels::kHeartbeat, &msg);
}

void PublishFault(lcm::LCM& bus, int32_t code, int8_t severity, bool latched, const std::string& message,
                  int64_t utime) {
  ecs_lcm::fault_t msg{};
  msg.utime = utime;
  msg.source = "firmware_bridge";
  msg.code = code;
  msg.severity = severity;
  msg.latched = latched;
  msg.message = message;
  bus.publish(channels::kFault, &msg);
  std::fprintf(stderr, "firmware_bridge: %s\n", message.c_str());
}

void Bridge::PublishFault(int32_t code, int8_t severity, bool latched, const std::string& message, int64_t utime) {
  ecs_bridge::PublishFault(bus_, code, severity, latched, message, utime);
}

void Bridge::Shutdown(int64_t now_wall_utime) {
  netft_.StopStreaming();
  guard_.Disarm();
  PublishFault(fault_t::FAULT_CLEARED, fault_t::SEVERITY_INFO, false, "shutting down; NetFT stop sent",
               now_wall_utime);
}

}  // namespace ecs_bridge
