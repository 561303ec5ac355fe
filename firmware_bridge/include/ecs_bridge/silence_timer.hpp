#pragma once

#include <algorithm>

namespace ecs_bridge {

// How long a source (the arm link, the F/T stream) has been silent while this process was listening.
//
// A gap between two checks longer than max_counted_gap_s means this process was not running either: the host
// stalled or the VM was paused, and the source, stalled with it, could not have been heard. Such a gap counts as
// max_counted_gap_s. A source that is really gone is still caught on time, because the checks go on at the control
// rate and their time adds up.
class SilenceTimer {
 public:
  explicit SilenceTimer(double max_counted_gap_s) : max_counted_gap_s_(max_counted_gap_s) {}

  void Heard(double now_s) {
    silent_s_ = 0.0;
    last_check_s_ = now_s;
  }
  // Returns the silence so far.
  double Check(double now_s) {
    if (last_check_s_ >= 0.0) silent_s_ += std::clamp(now_s - last_check_s_, 0.0, max_counted_gap_s_);
    last_check_s_ = now_s;
    return silent_s_;
  }
  double silent_s() const { return silent_s_; }

 private:
  double max_counted_gap_s_;
  double silent_s_ = 0.0;
  double last_check_s_ = -1.0;
};

// The bridge checks at 1 kHz; a check 10 ms late means the bridge itself was held up (the main loop's catch-up
// rule uses the same 10 periods).
constexpr double kMaxCountedCheckGapS = 0.01;

}  // namespace ecs_bridge
