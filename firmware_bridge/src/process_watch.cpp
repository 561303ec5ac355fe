#include "ecs_bridge/process_watch.hpp"

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

namespace ecs_bridge {

std::optional<ProcSample> ReadProc(int64_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/stat");
  if (!in) return std::nullopt;
  std::stringstream text;
  text << in.rdbuf();
  const std::string line = text.str();
  // The command name is in parentheses and may itself hold spaces or parentheses.
  const auto close = line.rfind(')');
  if (close == std::string::npos) return std::nullopt;
  std::istringstream fields(line.substr(close + 1));
  ProcSample s;
  std::string skip;
  int64_t utime = 0, stime = 0;
  fields >> s.state;
  for (int i = 0; i < 10; ++i) fields >> skip;  // ppid .. cmajflt
  fields >> utime >> stime;
  for (int i = 0; i < 6; ++i) fields >> skip;  // cutime .. itrealvalue
  fields >> s.start_ticks;
  if (!fields) return std::nullopt;
  s.cpu_ticks = utime + stime;
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  for (std::string row; std::getline(status, row);) {
    const auto colon = row.find(':');
    if (colon != std::string::npos && row.find("ctxt_switches") != std::string::npos) {
      s.switches += std::atoll(row.c_str() + colon + 1);
    }
  }
  return s;
}

void ProcessWatch::SetPid(int64_t pid) {
  if (pid <= 0 || pid == pid_) return;
  pid_ = pid;
  exited_ = have_first_ = have_cpu_ = have_sign_ = false;
}

void ProcessWatch::Sample(double now_s) {
  if (pid_ <= 0 || exited_) return;
  const auto got = read_(pid_);
  if (!got || got->state == 'Z' || got->state == 'X' || (have_first_ && got->start_ticks != start_ticks_)) {
    exited_ = true;
    return;
  }
  if (!have_first_) {
    have_first_ = true;
    start_ticks_ = got->start_ticks;
  }
  if (!have_sign_) {  // the silence began with the benefit of the doubt
    have_sign_ = true;
    last_sign_s_ = now_s;
  }
  if (got->state == 'R' || got->state == 'D' ||
      (have_cpu_ && (got->cpu_ticks != cpu_ticks_ || got->switches != switches_))) {
    last_sign_s_ = now_s;
  }
  have_cpu_ = true;
  cpu_ticks_ = got->cpu_ticks;
  switches_ = got->switches;
}

std::string ProcessWatch::Judge(double silent_s, double limit_s, double busy_limit_s) {
  if (silent_s > WatchAfter(limit_s)) Sample(silent_s);
  return Verdict(silent_s, silent_s, limit_s, busy_limit_s);
}

std::string ProcessWatch::Verdict(double silent_s, double now_s, double limit_s, double busy_limit_s) const {
  if (silent_s <= limit_s) return "";
  char why[128];
  if (pid_ <= 0) return "silent";
  if (exited_) {
    std::snprintf(why, sizeof(why), "pid %lld has exited", static_cast<long long>(pid_));
    return why;
  }
  if (silent_s > busy_limit_s) {
    std::snprintf(why, sizeof(why), "pid %lld runs but has said nothing for %.0f s (hung)",
                  static_cast<long long>(pid_), busy_limit_s);
    return why;
  }
  if (have_sign_ && now_s - last_sign_s_ <= limit_s) return "";
  const auto got = read_(pid_);
  const bool stopped = got && (got->state == 'T' || got->state == 't');
  std::snprintf(why, sizeof(why), "pid %lld is %s", static_cast<long long>(pid_), stopped ? "stopped" : "not running");
  return why;
}

}  // namespace ecs_bridge
