#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>

namespace ecs_bridge {

// Held up or gone: the bridge's half of ecs_runtime/liveness.py (the same rule, so both sides of the lockstep agree).
//
// Silence alone cannot tell a twin that is slow on a loaded host (rendering a frame beside other stacks) from one that
// is not there. The kernel can: a live, working process used CPU time, was waiting for a CPU (state R) or the disk
// (D), or woke up (its main thread's context switches). A silent peer is gone once it has also shown no such sign for the limit (dead, SIGSTOPped, blocked forever);
// one that keeps running but stays silent is hung after busy_limit_s. A pid never heard gets the plain silence rule.
struct ProcSample {
  char state = '?';          // the kernel's one-letter state
  int64_t cpu_ticks = 0;     // user + system time of all its threads
  int64_t start_ticks = 0;   // a pid reused by a new process reads differently
  int64_t switches = 0;      // context switches of its main thread: a loop that polls wakes, if it uses little CPU
};

// /proc/<pid>/stat, or nothing when there is no such process.
std::optional<ProcSample> ReadProc(int64_t pid);

class ProcessWatch {
 public:
  using Reader = std::function<std::optional<ProcSample>(int64_t)>;
  explicit ProcessWatch(Reader read = ReadProc) : read_(std::move(read)) {}

  void SetPid(int64_t pid);
  int64_t pid() const { return pid_; }
  // The peer spoke: the next silence starts afresh.
  void Quiet() { have_sign_ = false; }
  void Sample(double now_s);
  // Samples /proc once the silence is past WatchAfter(limit_s), on the silence's own time (only time the watcher ran
  // counts), and returns Verdict: empty while the silence may be load, else why the peer counts as gone.
  std::string Judge(double silent_s, double limit_s, double busy_limit_s);
  // Empty while the silence may be load; else why the peer counts as gone. Sample() first.
  std::string Verdict(double silent_s, double now_s, double limit_s, double busy_limit_s) const;

 private:
  Reader read_;
  int64_t pid_ = -1;
  bool exited_ = false;
  bool have_first_ = false;
  int64_t start_ticks_ = 0;
  bool have_cpu_ = false;
  int64_t cpu_ticks_ = 0;
  int64_t switches_ = 0;
  bool have_sign_ = false;
  double last_sign_s_ = 0.0;
};

// Silence shorter than this is the normal wait for an answer: /proc is not read for it. Early enough for a verdict at
// limit_s to rest on samples.
constexpr double kWatchAfterS = 0.1;
inline double WatchAfter(double limit_s) { return limit_s * 0.5 < kWatchAfterS ? limit_s * 0.5 : kWatchAfterS; }

}  // namespace ecs_bridge
